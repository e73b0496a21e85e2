"""Checking a domain folder: every problem of its vocabulary and tasks, with file, line and column.

`check_domain_folder(DIR)` returns the built Domain when there is no problem, and every task's
source text (the macros it uses, then its statement), which is what `aogplan domain export`
writes back; `load_domain_with_sources(DIR)` raises one DomainError naming every problem.

    from ml.domain.folder import check_domain_folder
    result = check_domain_folder("my-domain/")
    for problem in result.problems:
        print(problem)          # my-domain/tasks.aog:7:12: unknown action 'grab'; allowed: ...
"""

from __future__ import annotations

import json
from pathlib import Path

from ml.domain.aog_text import MacroDef, parse_aog_text
from ml.domain.domain import Domain, Task
from ml.domain.errors import DomainError
from ml.domain.validate import (
    DomainCheck,
    Problem,
    check_aog_text,
    check_vocabulary,
    macro_body,
    problem_from_error,
)


def check_domain_folder(folder: str | Path) -> DomainCheck:
    folder = Path(folder)
    result = DomainCheck(None)
    if not folder.is_dir():
        result.problems.append(Problem(str(folder), 0, 0, "not a folder"))
        return result
    vocab_file = folder / "vocabulary.json"
    if not vocab_file.is_file():
        result.problems.append(
            Problem(str(folder), 0, 0, "missing vocabulary.json (actions, objects, classes)")
        )
        return result
    try:
        vocab_text = vocab_file.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        result.problems.append(Problem(str(vocab_file), 0, 0, "not UTF-8 text"))
        return result
    vocabulary, vocab_data, problems = check_vocabulary(vocab_text, str(vocab_file))
    result.problems.extend(problems)
    if vocabulary is None:
        return result
    aog_files = sorted(folder.glob("*.aog"))
    json_tasks = folder / "tasks.json"
    if not aog_files and not json_tasks.exists():
        result.problems.append(
            Problem(str(folder), 0, 0, "no tasks: expected one or more *.aog files")
        )
        return result
    tasks: list[Task] = []
    where: dict[str, tuple[str, int]] = {}
    numbers: dict[int, tuple[str, str, int]] = {}
    texts: dict[Path, str] = {}
    for path in aog_files:
        try:
            texts[path] = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            result.problems.append(Problem(str(path), 0, 0, "not UTF-8 text"))
    # The macros of a folder are shared by its files (macros.aog + tasks.aog); a name two
    # files define differently is a problem, since a use could not say which it means.
    shared: dict[str, tuple[MacroDef, Path]] = {}
    for path, text in texts.items():
        try:
            defs, _ = parse_aog_text(text, str(path), [])
        except DomainError:
            continue
        for m in defs:
            if m.name not in shared:
                shared[m.name] = (m, path)
            elif macro_body(shared[m.name][0]) != macro_body(m):
                first, where_first = shared[m.name]
                result.problems.append(
                    Problem(
                        str(path),
                        m.line,
                        1,
                        f"macro {m.name} is also defined, differently, in {where_first}:"
                        f"{first.line}; macros are shared by the folder's files",
                    )
                )
    for path, text in texts.items():
        library = [m for m, where_defined in shared.values() if where_defined != path]
        parsed, problems = check_aog_text(text, vocabulary, str(path), library)
        result.problems.extend(problems)
        for p in parsed:
            t = p.definition
            clash = None
            if t.name in where:
                first = where[t.name]
                clash = f"duplicate task name {t.name!r} (also {first[0]}:{first[1]})"
            elif t.index in numbers:
                other = numbers[t.index]
                clash = (
                    f"task {t.name}: number {t.index} is already task {other[0]!r} "
                    f"({other[1]}:{other[2]})"
                )
            if clash:
                result.problems.append(Problem(str(path), t.line, 1, clash))
                continue
            where[t.name] = (str(path), t.line)
            numbers[t.index] = (t.name, str(path), t.line)
            result.sources[t.name] = p.source
            if p.aog is not None:
                tasks.append(Task(t.index, t.name, t.title, t.seen, p.aog))
    if json_tasks.exists():
        try:
            data = json.loads(json_tasks.read_text(encoding="utf-8"))
            data["vocabulary"] = vocab_data
            for task in Domain.from_dict(data, file=str(json_tasks)).tasks.values():
                if task.name in where or task.index in numbers:
                    result.problems.append(
                        Problem(
                            str(json_tasks),
                            0,
                            0,
                            f"task {task.name!r} (number {task.index}) is also in an .aog file",
                        )
                    )
                    continue
                where[task.name] = (str(json_tasks), 0)
                numbers[task.index] = (task.name, str(json_tasks), 0)
                tasks.append(task)
        except json.JSONDecodeError as exc:
            result.problems.append(
                Problem(str(json_tasks), exc.lineno, exc.colno, f"not valid JSON: {exc.msg}")
            )
        except (DomainError, TypeError, AttributeError, KeyError) as exc:
            result.problems.append(Problem(str(json_tasks), 0, 0, str(exc)))
    if result.problems:
        return result
    name = vocab_data.get("name", folder.resolve().name)
    try:
        result.domain = Domain(name, vocabulary, tasks)
    except DomainError as exc:
        result.problems.append(problem_from_error(exc, str(folder)))
    return result


def load_domain_with_sources(folder: str | Path) -> tuple[Domain, dict[str, str]]:
    """The domain of a folder and its tasks' texts; DomainError naming every problem."""
    result = check_domain_folder(folder)
    if result.problems or result.domain is None:
        raise DomainError("; ".join(str(p) for p in result.problems), file=str(folder))
    return result.domain, result.sources
