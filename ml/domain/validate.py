"""Checking a vocabulary or AOG text: every problem, with file, line and column.

`load_domain` stops at the first problem; a person fixing a domain wants the whole list, each
naming where it is and what is allowed. A whole folder is checked by `ml.domain.folder`; the
service checks one changed vocabulary or task text with the same functions.

    problems = check_vocabulary_data({"actions": ["grasp"], ...}, file="vocabulary.json")
    task, problems = check_task_text(text, vocabulary, file="make_tea.aog")
    for problem in problems:
        print(problem)          # make_tea.aog:7:12: unknown action 'grab'; allowed: ...
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from typing import Any

from ml.domain.aog import AOG
from ml.domain.aog_text import (
    Expr,
    MacroDef,
    TaskDef,
    expand_task,
    parse_aog_text,
    parse_task_graph,
)
from ml.domain.domain import Domain
from ml.domain.errors import DomainError
from ml.domain.vocabulary import TASK_FAIL, Vocabulary

NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
VOCABULARY_KEYS = ("actions", "objects", "classes")


@dataclass(frozen=True)
class Problem:
    file: str
    line: int  # 1-based; 0 where the problem has no single line
    column: int
    message: str

    def __str__(self) -> str:
        where = self.file or "<input>"
        if self.line:
            where += f":{self.line}:{self.column or 1}"
        return f"{where}: {self.message}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "line": self.line,
            "column": self.column,
            "message": self.message,
        }


@dataclass
class DomainCheck:
    domain: Domain | None
    problems: list[Problem] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)  # task name -> its text

    @property
    def ok(self) -> bool:
        return not self.problems and self.domain is not None


def problem_from_error(exc: DomainError, file: str) -> Problem:
    message = re.sub(r"^line \d+( \(end of file\))?: ", "", exc.problem)
    if exc.path and exc.line == 0:
        message = f"{exc.path}: {message}"
    return Problem(exc.file or file, exc.line, exc.column, message)


def _locate(text: str, needle: str, occurrence: int = 1) -> tuple[int, int]:
    """Line and column of the n-th `"needle"` in a JSON text (0, 0 if absent)."""
    pos = -1
    for _ in range(occurrence):
        pos = text.find(f'"{needle}"', pos + 1)
        if pos < 0:
            return 0, 0
    line = text.count("\n", 0, pos) + 1
    return line, pos - (text.rfind("\n", 0, pos) + 1) + 1


# -- vocabulary ------------------------------------------------------------------------


def check_vocabulary(
    text: str, file: str = "vocabulary.json"
) -> tuple[Vocabulary | None, Any, list[Problem]]:
    """The vocabulary of a `vocabulary.json` text, its parsed JSON, and every problem."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        return None, None, [Problem(file, exc.lineno, exc.colno, f"not valid JSON: {exc.msg}")]
    problems = check_vocabulary_data(data, file, text)
    if problems:
        return None, data, problems
    return Vocabulary.from_dict(data, file=file), data, []


def check_vocabulary_data(data: Any, file: str = "vocabulary", text: str = "") -> list[Problem]:
    problems: list[Problem] = []

    def add(message: str, needle: str = "", occurrence: int = 1) -> None:
        line, column = _locate(text, needle, occurrence) if needle and text else (0, 0)
        problems.append(Problem(file, line, column, message))

    if not isinstance(data, dict):
        add(f"the vocabulary is a JSON object with {', '.join(VOCABULARY_KEYS)}")
        return problems
    for key in VOCABULARY_KEYS:
        if key not in data:
            add(f"missing key {key!r}; a vocabulary has {', '.join(VOCABULARY_KEYS)}")
    if "name" in data and not (isinstance(data["name"], str) and NAME.match(data["name"])):
        add(f"name: {data['name']!r} is not a name (letters, digits, _)", "name")
    names: dict[str, list[str]] = {}
    for key, kind in (("actions", "action"), ("objects", "object")):
        values = data.get(key)
        if key not in data:
            continue
        if not isinstance(values, list):
            add(f"{key}: a list of names, got {type(values).__name__}", key)
            continue
        count: dict[str, int] = {}
        for value in values:
            if not isinstance(value, str) or not NAME.match(value):
                add(
                    f"{key}: {value!r} is not a name (letters, digits, _; no digit first)",
                    str(value) if isinstance(value, str) else key,
                )
                continue
            count[value] = count.get(value, 0) + 1
            if count[value] == 2:
                add(f"{key}: duplicate {kind} {value!r}", value, 2)
            if value == TASK_FAIL:
                add(f"{key}: {TASK_FAIL!r} is reserved (every task may end in task_fail)", value)
        names[key] = list(count)
    classes = data.get("classes")
    if "classes" in data and not isinstance(classes, dict):
        add("classes: an object {class: {attribute: [values, default first]}}", "classes")
    elif isinstance(classes, dict):
        objects = names.get("objects", [])
        for cls, attrs in classes.items():
            if objects and cls not in objects:
                add(
                    f"classes: scene class {cls!r} is not one of the objects: {', '.join(objects)}",
                    cls,
                )
            if attrs is None:
                continue
            if not isinstance(attrs, dict):
                add(f"classes.{cls}: an object {{attribute: [values, default first]}}", cls)
                continue
            for attr, values in attrs.items():
                if not NAME.match(attr):
                    add(f"classes.{cls}: attribute {attr!r} is not a name", attr)
                if not isinstance(values, list) or not values:
                    add(
                        f"classes.{cls}.{attr}: a non-empty list of values, the default first", attr
                    )
                    continue
                bad = [v for v in values if not isinstance(v, str) or not v]
                if bad:
                    add(f"classes.{cls}.{attr}: values are non-empty strings, got {bad[0]!r}", attr)
                elif len(set(values)) != len(values):
                    dup = next(v for v in values if values.count(v) > 1)
                    add(f"classes.{cls}.{attr}: duplicate value {dup!r}", attr)
    return problems


# -- AOG text ---------------------------------------------------------------------------


def _leaf_problems(
    expr: Expr,
    vocabulary: Vocabulary,
    macros: dict[str, MacroDef],
    params: tuple[str, ...],
    file: str,
) -> list[Problem]:
    """Unknown actions and objects in leaves, at their line and column."""
    out: list[Problem] = []

    def visit(e: Expr) -> None:
        if e.kind == "call" and e.name not in macros:
            if e.name == TASK_FAIL:
                ok = (
                    len(e.items) == 1 and e.items[0].kind == "name" and e.items[0].name == TASK_FAIL
                )
                if not ok:
                    out.append(
                        Problem(
                            file, e.line, e.column, "the fail leaf is written task_fail(task_fail)"
                        )
                    )
            elif e.name not in vocabulary.actions:
                out.append(
                    Problem(
                        file,
                        e.line,
                        e.column,
                        f"unknown action {e.name!r}; allowed: {', '.join(vocabulary.actions)}"
                        f", {TASK_FAIL} (or a macro of this file)",
                    )
                )
            if len(e.items) == 1 and e.items[0].kind == "name":
                obj = e.items[0]
                known = (
                    obj.name in vocabulary.objects or obj.name in params or obj.name == TASK_FAIL
                )
                if not known and obj.name not in macros:
                    out.append(
                        Problem(
                            file,
                            obj.line,
                            obj.column,
                            f"unknown object {obj.name!r}; allowed: "
                            f"{', '.join(vocabulary.objects)}",
                        )
                    )
            for item in e.items:
                if item.kind != "name":
                    visit(item)
            return
        for item in e.items:
            visit(item)

    visit(expr)
    return out


def _macros_used(expr: Expr, macros: dict[str, MacroDef]) -> list[str]:
    """Macro names `expr` uses, transitively, in first-use order (definitions before uses)."""
    order: list[str] = []

    def visit(e: Expr) -> None:
        if e.kind in ("name", "call") and e.name in macros and e.name not in order:
            order.append(e.name)
            visit(macros[e.name].body)
        for item in e.items:
            visit(item)

    visit(expr)
    return order


@dataclass
class ParsedTask:
    definition: TaskDef
    aog: AOG | None
    source: str


def check_aog_text(
    text: str,
    vocabulary: Vocabulary,
    file: str = "",
    library: list[MacroDef] = (),  # type: ignore[assignment]
) -> tuple[list[ParsedTask], list[Problem]]:
    """Every task of one AOG text file, expanded and checked against `vocabulary`;
    `library`: macros of the folder's other files, usable here unless redefined."""
    errors: list[DomainError] = []
    macros, tasks = parse_aog_text(text, file, errors)
    problems = [problem_from_error(e, file) for e in errors]
    own = {m.name for m in macros}
    borrowed = [m for m in library if m.name not in own]
    return _check_tasks(macros, tasks, vocabulary, file, problems, borrowed), problems


def check_task_text(
    text: str,
    vocabulary: Vocabulary,
    *,
    name: str,
    index: int,
    title: str,
    seen: bool,
    file: str = "aog",
    library: list[MacroDef] = (),  # type: ignore[assignment]
) -> tuple[ParsedTask | None, list[Problem]]:
    """One task from an editor's text: macros, then either its graph (`Task(A[ ... ])`) or a
    `task N name "title" seen = ...` statement for `name`. The task as parsed, or problems.

    `library`: macros the text may use without defining them (those of the stored tasks); a
    macro the text defines wins over the library's of the same name."""
    errors: list[DomainError] = []
    macros, tasks, body, body_source = parse_task_graph(text, file, errors)
    problems = [problem_from_error(e, file) for e in errors]
    own = {m.name for m in macros}
    borrowed = [m for m in library if m.name not in own]
    if body is not None:
        if tasks:
            problems.append(
                Problem(file, tasks[0].line, 1, "give the graph or a task statement, not both")
            )
        header = f'task {index} {name} "{title}" {"seen" if seen else "unseen"} =\n    '
        tasks = [TaskDef(index, name, title, seen, body, body.line, header + body_source)]
    elif len(tasks) > 1:
        problems.append(Problem(file, tasks[1].line, 1, "the text holds one task; found more"))
    elif not tasks:
        if not problems:
            problems.append(
                Problem(
                    file, 0, 0, "no graph: end the text with the task's graph, e.g. Task(A[ ... ])"
                )
            )
        return None, problems
    elif tasks[0].name != name:
        problems.append(
            Problem(
                file, tasks[0].line, 1, f"the statement is for task {tasks[0].name!r}, not {name!r}"
            )
        )
    if problems:
        return None, problems
    parsed = _check_tasks(macros, tasks, vocabulary, file, problems, borrowed)
    if problems:
        return None, problems
    return parsed[0], []


def macro_body(macro: MacroDef) -> str:
    """A macro's definition without spacing or comments, to compare two files' definitions."""
    return re.sub(r"#[^\n]*|\s+", "", macro.source)


def macro_library(texts: list[str]) -> list[MacroDef]:
    """The macros of stored task texts, the first definition of each name."""
    out: dict[str, MacroDef] = {}
    for text in texts:
        try:
            macros, _ = parse_aog_text(text)
        except DomainError:
            continue
        for m in macros:
            out.setdefault(m.name, m)
    return list(out.values())


def _check_tasks(
    macros: list[MacroDef],
    tasks: list[TaskDef],
    vocabulary: Vocabulary,
    file: str,
    problems: list[Problem],
    borrowed: list[MacroDef] = (),  # type: ignore[assignment]
) -> list[ParsedTask]:
    by_name = {m.name: m for m in [*macros, *borrowed]}
    for m in macros:
        if len(set(m.params)) != len(m.params):
            problems.append(Problem(file, m.line, 1, f"macro {m.name}: a parameter is named twice"))
        if m.name in vocabulary.actions and not m.params:
            pass  # a parameterless macro named like an action is still a macro: allowed
        problems.extend(_leaf_problems(m.body, vocabulary, by_name, m.params, file))
    parsed: list[ParsedTask] = []
    for t in tasks:
        leaf_problems = _leaf_problems(t.body, vocabulary, by_name, (), file)
        problems.extend(leaf_problems)
        if t.index < 1:
            problems.append(Problem(file, t.line, 1, f"task {t.name}: task numbers start at 1"))
        aog = None
        try:
            aog = AOG.from_dict(
                expand_task(t, list(by_name.values()), file=file),
                vocabulary,
                task=t.name,
                file=file,
            )
            aog.parses()  # a graph with too many parses is refused here, not at training
        except DomainError as exc:
            if not leaf_problems:  # the leaf check already named these at their column
                problem = problem_from_error(exc, file)
                if not problem.line:
                    problem = Problem(file, t.line, 1, f"task {t.name}: {problem.message}")
                problems.append(problem)
        except ValueError as exc:
            problems.append(Problem(file, t.line, 1, f"task {t.name}: {exc}"))
        own_order = {m.name: i for i, m in enumerate([*macros, *borrowed])}
        used = sorted(_macros_used(t.body, by_name), key=lambda n: own_order[n])
        source = "\n".join([*(by_name[n].source for n in used), t.source])
        parsed.append(ParsedTask(t, aog, source))
    return parsed
