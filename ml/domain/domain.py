"""A domain: its vocabulary and its tasks, each with an AOG; loaded from data files.

A domain folder holds `vocabulary.json` and the task graphs, either in the text notation
(`*.aog`, see ml.domain.aog_text) or in the storage form (`tasks.json`, what `Domain.to_dict`
writes).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ml.domain.aog import AOG
from ml.domain.aog_text import expand_task, parse_aog_text
from ml.domain.errors import DomainError
from ml.domain.vocabulary import Vocabulary


@dataclass(frozen=True)
class Task:
    index: int  # 1-based, the paper's task number; the task one-hot uses it
    name: str
    title: str
    seen: bool  # False: no human annotation; models meet it through generated samples only
    aog: AOG


class Domain:
    def __init__(self, name: str, vocabulary: Vocabulary, tasks: list[Task]) -> None:
        self.name = name
        self.vocabulary = vocabulary
        self.tasks: dict[str, Task] = {}
        for task in sorted(tasks, key=lambda t: t.index):
            if task.name in self.tasks:
                raise DomainError(f"duplicate task name {task.name!r}", path=task.name)
            self.tasks[task.name] = task
        indices = [t.index for t in self.tasks.values()]
        if len(set(indices)) != len(indices):
            raise DomainError(f"duplicate task numbers in {indices}")
        self._rows = {name: r for r, name in enumerate(self.tasks)}

    def task(self, name: str) -> Task:
        try:
            return self.tasks[name]
        except KeyError:
            raise KeyError(f"unknown task {name!r}; allowed: {', '.join(self.tasks)}") from None

    def task_rows(self, names: Iterable[str]) -> list[int]:
        """Each task's row in the domain's task order (what the graph tables, the prefix
        automaton and the models index tasks by); ValueError naming an unknown task."""
        try:
            return [self._rows[name] for name in names]
        except KeyError as exc:
            raise ValueError(
                f"unknown task {exc.args[0]!r}; tasks: {', '.join(self.tasks)}"
            ) from None

    @property
    def task_names(self) -> list[str]:
        return list(self.tasks)

    @property
    def n_tasks(self) -> int:
        # The task one-hot is indexed by task number, so leave room for the largest.
        return max(t.index for t in self.tasks.values())

    @property
    def max_nodes(self) -> int:
        """The largest graph: every AOG encoding is padded to it."""
        return max(len(t.aog) for t in self.tasks.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "vocabulary": self.vocabulary.to_dict(),
            "tasks": [
                {
                    "index": t.index,
                    "name": t.name,
                    "title": t.title,
                    "seen": t.seen,
                    "aog": t.aog.to_dict(),
                }
                for t in self.tasks.values()
            ],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, file: str = "") -> Domain:
        vocabulary = Vocabulary.from_dict(data.get("vocabulary", {}), file=file)
        tasks = []
        for i, item in enumerate(data.get("tasks", [])):
            for key in ("index", "name", "aog"):
                if key not in item:
                    raise DomainError(f"task needs {key!r}", file=file, path=f"tasks[{i}]")
            aog = AOG.from_dict(item["aog"], vocabulary, task=item["name"], file=file)
            tasks.append(
                Task(
                    int(item["index"]),
                    item["name"],
                    item.get("title", item["name"]),
                    bool(item.get("seen", True)),
                    aog,
                )
            )
        return cls(data.get("name", "domain"), vocabulary, tasks)

    def hash(self) -> str:
        """A fingerprint of the vocabulary and every AOG: checkpoints refuse another one."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()


def load_domain(folder: str | Path) -> Domain:
    folder = Path(folder)
    vocab_file = folder / "vocabulary.json"
    try:
        vocab_data = json.loads(vocab_file.read_text())
    except FileNotFoundError:
        raise DomainError("missing vocabulary.json", file=str(folder)) from None
    except json.JSONDecodeError as exc:
        raise DomainError(f"invalid JSON: {exc}", file=str(vocab_file)) from None
    vocabulary = Vocabulary.from_dict(vocab_data, file=str(vocab_file))
    tasks: list[Task] = []
    for path in sorted(folder.glob("*.aog")):
        macros, task_defs = parse_aog_text(path.read_text(), file=str(path))
        for t in task_defs:
            aog = AOG.from_dict(
                expand_task(t, macros, file=str(path)), vocabulary, task=t.name, file=str(path)
            )
            tasks.append(Task(t.index, t.name, t.title, t.seen, aog))
    json_tasks = folder / "tasks.json"
    if json_tasks.exists():
        data = json.loads(json_tasks.read_text())
        data["vocabulary"] = vocab_data
        tasks.extend(Domain.from_dict(data, file=str(json_tasks)).tasks.values())
    if not tasks:
        raise DomainError("no tasks: expected *.aog or tasks.json", file=str(folder))
    try:
        return Domain(vocab_data.get("name", folder.name), vocabulary, tasks)
    except DomainError as exc:
        raise DomainError(exc.problem, file=str(folder), path=exc.path) from None
