"""The text notation of AOGs used by the spec and the bundled domain files.

    Reach(X)  = O{ move_to(X) | ε }          # a macro with a parameter
    GetCup    = A[ Reach(cup), grasp(cup) ]  # a macro without one
    task 1 pour_cup_into_bowl "pour the water in the cup into the bowl" seen =
        O{ A[GetCup, pour_into(bowl)] | task_fail(task_fail) }

`A[...]` is an and-node (children in time order), `O{a | b}` an or-node, `ε` an empty
and-node, `name(arg)` a macro use when `name` is a macro and a leaf `action(object)`
otherwise. Each macro use is a fresh copy of its nodes. A macro argument may be any
expression. Parsing yields the storage form of `AOG.to_dict()`, validated by `AOG.from_dict`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, NoReturn

from ml.domain.errors import DomainError

# "A[" and "O{" come before names, or "O" would lex as a name.
_TOKEN = re.compile(
    r'\s+|#[^\n]*|(?P<str>"[^"\n]*")|(?P<int>\d+)|(?P<punct>A\[|O\{|[\[\]{}()|,=])'
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<eps>ε)"
)


@dataclass
class _Tok:
    kind: str
    text: str
    line: int
    column: int  # 1-based
    start: int  # offsets in the text: a statement's source is text[start:end]
    end: int


@dataclass
class Expr:
    kind: str  # and | or | call | name
    name: str = ""
    items: tuple[Expr, ...] = ()
    line: int = 0
    column: int = 0


@dataclass
class MacroDef:
    name: str
    params: tuple[str, ...]
    body: Expr
    line: int
    source: str = ""  # the statement as written


@dataclass
class TaskDef:
    index: int
    name: str
    title: str
    seen: bool
    body: Expr
    line: int
    source: str = ""  # the statement as written


def _tokenize(text: str, file: str) -> list[_Tok]:
    tokens, pos, line, line_start = [], 0, 1, 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise DomainError(
                f"line {line}: unexpected character {text[pos]!r}",
                file=file,
                line=line,
                column=pos - line_start + 1,
            )
        if m.lastgroup:
            tokens.append(_Tok(m.lastgroup, m.group(), line, pos - line_start + 1, pos, m.end()))
        newlines = m.group().count("\n")
        if newlines:
            line += newlines
            line_start = pos + m.group().rindex("\n") + 1
        pos = m.end()
    return tokens


class _Parser:
    def __init__(self, text: str, file: str) -> None:
        self.file, self.text = file, text
        self.toks = _tokenize(text, file)
        self.i = 0
        # A task edited on its own (the API, the editor): macros, then its graph, no header.
        self.allow_body = False
        self.body: Expr | None = None
        self.body_source = ""

    def peek(self, offset: int = 0) -> _Tok | None:
        j = self.i + offset
        return self.toks[j] if j < len(self.toks) else None

    def error(self, problem: str) -> DomainError:
        tok = self.peek()
        line, column = (tok.line, tok.column) if tok is not None else (0, 0)
        if tok is not None:
            where = f"line {tok.line}"
        elif self.toks:
            last = self.toks[-1]
            line, column = last.line, last.column + len(last.text)
            where = f"line {last.line} (end of file)"
        else:
            where = "end of file"
        return DomainError(f"{where}: {problem}", file=self.file, line=line, column=column)

    def take(self, text: str | None = None, kind: str | None = None) -> _Tok:
        tok = self.peek()
        if tok is None or (text and tok.text != text) or (kind and tok.kind != kind):
            found = repr(tok.text) if tok else "end of file"
            raise self.error(f"expected {text or kind}, found {found}")
        self.i += 1
        return tok

    def statements(
        self, problems: list[DomainError] | None = None
    ) -> tuple[list[MacroDef], list[TaskDef]]:
        """Every statement; with `problems`, a bad one is recorded there and parsing goes on
        at the next line that starts with a name in its first column (a statement's start)."""
        macros, tasks = [], []
        while self.peek() is not None:
            tok = self.peek()
            try:
                if tok.kind == "name" and tok.text == "task":
                    tasks.append(self.task())
                elif self.allow_body and not self._is_definition():
                    if self.body is not None:
                        raise self.error("a second graph: the text holds one task's graph")
                    self.body = self.expr()
                    self.body_source = self._source(tok)
                elif tok.kind == "name":
                    macros.append(self.macro())
                else:
                    raise self.error(f"expected a macro or a task definition, found {tok.text!r}")
            except DomainError as exc:
                if problems is None:
                    raise
                problems.append(exc)
                self.i = max(self.i, self.toks.index(tok) + 1)
                while self.peek() is not None and not (
                    self.peek().column == 1 and self.peek().kind == "name"
                ):
                    self.i += 1
        return macros, tasks

    def _is_definition(self) -> bool:
        """Whether a macro definition starts here (`Name =` or `Name(P, ...) =`)."""
        tok, nxt = self.peek(), self.peek(1)
        if tok is None or tok.kind != "name" or nxt is None:
            return False
        if nxt.text == "=":
            return True
        if nxt.text != "(":
            return False
        j = self.i + 2
        while j < len(self.toks) and self.toks[j].text != ")":
            if self.toks[j].kind not in ("name",) and self.toks[j].text != ",":
                return False
            j += 1
        return j + 1 < len(self.toks) and self.toks[j + 1].text == "="

    def _source(self, first: _Tok) -> str:
        return self.text[first.start : self.toks[self.i - 1].end]

    def task(self) -> TaskDef:
        first = self.take("task")
        line = first.line
        index = int(self.take(kind="int").text)
        name = self.take(kind="name").text
        title = self.take(kind="str").text.strip('"')
        seen_tok = self.take(kind="name")
        if seen_tok.text not in ("seen", "unseen"):
            raise self.error(f"expected 'seen' or 'unseen', found {seen_tok.text!r}")
        self.take("=")
        body = self.expr()
        return TaskDef(index, name, title, seen_tok.text == "seen", body, line, self._source(first))

    def macro(self) -> MacroDef:
        tok = self.take(kind="name")
        params: list[str] = []
        if self.peek() and self.peek().text == "(":
            self.take("(")
            params.append(self.take(kind="name").text)
            while self.peek() and self.peek().text == ",":
                self.take(",")
                params.append(self.take(kind="name").text)
            self.take(")")
        self.take("=")
        body = self.expr()
        return MacroDef(tok.text, tuple(params), body, tok.line, self._source(tok))

    def expr(self) -> Expr:
        tok = self.peek()
        if tok is None:
            raise self.error("expected an expression")
        if tok.text == "A[":
            return Expr("and", items=self.items("A[", "]", ","), line=tok.line, column=tok.column)
        if tok.text == "O{":
            return Expr("or", items=self.items("O{", "}", "|"), line=tok.line, column=tok.column)
        if tok.kind == "eps":
            self.take()
            return Expr("and", line=tok.line, column=tok.column)
        if tok.kind == "name":
            self.take()
            # A name directly followed by "(" is a call: a leaf or a macro use. A name on
            # the next line is a new statement, never a call.
            nxt = self.peek()
            if nxt is not None and nxt.text == "(" and nxt.line == tok.line:
                items = self.items("(", ")", ",")
                return Expr("call", tok.text, items, line=tok.line, column=tok.column)
            return Expr("name", tok.text, line=tok.line, column=tok.column)
        raise self.error(f"expected an expression, found {tok.text!r}")

    def items(self, open_: str, close: str, sep: str) -> tuple[Expr, ...]:
        self.take(open_)
        out: list[Expr] = []
        if self.peek() and self.peek().text == close:
            self.take(close)
            return ()
        out.append(self.expr())
        while self.peek() and self.peek().text == sep:
            self.take(sep)
            out.append(self.expr())
        self.take(close)
        return tuple(out)


def parse_aog_text(
    text: str, file: str = "", problems: list[DomainError] | None = None
) -> tuple[list[MacroDef], list[TaskDef]]:
    """Macros and tasks of one file. Without `problems` the first error is raised; with it,
    every error is appended there and the statements that parsed are returned."""
    try:
        parser = _Parser(text, file)
    except DomainError as exc:  # a character the notation does not have
        if problems is None:
            raise
        problems.append(exc)
        return [], []
    macros, tasks = parser.statements(problems)
    return _distinct_macros(macros, file, problems), tasks


def _distinct_macros(
    macros: list[MacroDef], file: str, problems: list[DomainError] | None
) -> list[MacroDef]:
    seen: dict[str, MacroDef] = {}
    kept: list[MacroDef] = []
    for m in macros:
        if m.name in seen:
            error = DomainError(
                f"line {m.line}: duplicate macro {m.name!r} (first defined on line "
                f"{seen[m.name].line})",
                file=file,
                line=m.line,
                column=1,
            )
            if problems is None:
                raise error
            problems.append(error)
            continue
        seen[m.name] = m
        kept.append(m)
    return kept


def parse_task_graph(
    text: str, file: str = "", problems: list[DomainError] | None = None
) -> tuple[list[MacroDef], list[TaskDef], Expr | None, str]:
    """Macros and either task statements or one bare graph expression (what an editor holds
    for one task: `Reach(X) = O{ move_to(X) | ε }` lines, then `Task(A[ ... ])`). Returns
    (macros, tasks, body, the body's source)."""
    try:
        parser = _Parser(text, file)
    except DomainError as exc:
        if problems is None:
            raise
        problems.append(exc)
        return [], [], None, ""
    parser.allow_body = True
    macros, tasks = parser.statements(problems)
    return _distinct_macros(macros, file, problems), tasks, parser.body, parser.body_source


def expand_task(task: TaskDef, macros: list[MacroDef], file: str = "") -> dict[str, Any]:
    """Expand macros into the storage form of one task's AOG (node ids are tree paths)."""
    by_name = {m.name: m for m in macros}
    nodes: list[dict[str, Any]] = []

    def fail(expr: Expr, message: str) -> NoReturn:
        raise DomainError(
            f"line {expr.line}: {message}",
            file=file,
            path=task.name,
            line=expr.line,
            column=expr.column,
        )

    # env maps a macro parameter to its argument and the environment the argument was
    # written in, so an argument may itself use the caller's parameters.
    def emit(expr: Expr, env: dict, node_id: str, stack: tuple[str, ...], label: str):
        if expr.kind == "name" and expr.name in env:
            arg, arg_env = env[expr.name]
            return emit(arg, arg_env, node_id, stack, label or expr.name)
        if expr.kind in ("name", "call") and expr.name in by_name:
            macro = by_name[expr.name]
            if macro.name in stack:
                chain = " -> ".join((*stack, macro.name))
                fail(expr, f"cycle in macros: {chain}")
            if len(expr.items) != len(macro.params):
                fail(
                    expr,
                    f"macro {macro.name} takes {len(macro.params)} "
                    f"argument(s), got {len(expr.items)}",
                )
            args = {p: _bind(a, env) for p, a in zip(macro.params, expr.items, strict=True)}
            shown = macro.name + (
                "(" + ", ".join(_show(a) for a, _ in args.values()) + ")" if args else ""
            )
            return emit(macro.body, args, node_id, (*stack, macro.name), label or shown)
        if expr.kind == "name":
            fail(expr, f"unknown macro {expr.name!r}")
        if expr.kind == "call":
            if len(expr.items) != 1:
                fail(
                    expr,
                    f"a leaf is action(object), got {expr.name} with {len(expr.items)} arguments",
                )
            obj, _ = _bind(expr.items[0], env)
            if obj.kind != "name":
                fail(expr, f"the object of {expr.name}(...) must be a name")
            nodes.append({"id": node_id, "type": "leaf", "action": expr.name, "object": obj.name})
            return
        item: dict[str, Any] = {"id": node_id, "type": expr.kind, "children": []}
        if label:
            item["label"] = label
        elif expr.kind == "and" and not expr.items:
            item["label"] = "ε"
        nodes.append(item)
        for i, child in enumerate(expr.items):
            child_id = f"{node_id}.{i}"
            item["children"].append(child_id)
            emit(child, env, child_id, stack, "")

    emit(task.body, {}, "root", (), "Task")
    _label_inline_or_nodes(nodes)
    return {"root": "root", "nodes": nodes}


def _label_inline_or_nodes(nodes: list[dict[str, Any]]) -> None:
    """An or-node written inline gets its notation as label, e.g. `O{open(tea_box) | ε}`."""
    by_id = {n["id"]: n for n in nodes}

    def short(node: dict[str, Any]) -> str:
        if node["type"] == "leaf":
            return f"{node['action']}({node['object']})"
        return node.get("label") or "…"

    for node in nodes:
        if node["type"] == "or" and not node.get("label"):
            node["label"] = "O{" + " | ".join(short(by_id[c]) for c in node["children"]) + "}"


def _bind(expr: Expr, env: dict) -> tuple[Expr, dict]:
    """An argument with the environment it is to be read in (parameters looked through)."""
    while expr.kind == "name" and expr.name in env:
        expr, env = env[expr.name]
    return expr, env


def _show(expr: Expr) -> str:
    return expr.name if expr.kind == "name" else expr.kind


def graph_text(aog: dict[str, Any]) -> str:
    """The storage form written back as one expression of the notation (macros expanded):
    for a graph stored without its source text."""
    by_id = {n["id"]: n for n in aog["nodes"]}

    def write(node_id: str) -> str:
        node = by_id[node_id]
        if node["type"] == "leaf":
            return f"{node['action']}({node['object']})"
        children = [write(c) for c in node.get("children", [])]
        if node["type"] == "or":
            return "O{ " + " | ".join(children) + " }"
        return "A[ " + ", ".join(children) + " ]" if children else "ε"

    return write(aog.get("root", aog["nodes"][0]["id"])) + "\n"
