"""A reader of PVL (Parameter Value Language) text as ISIS writes it: labels and control networks.

ISIS labels and PVL control networks use a small part of PVL: ``Object = Name`` ... ``End_Object`` and
``Group = Name`` ... ``End_Group`` blocks, ``Key = value`` statements whose value is a bare word, a number, a
quoted string (which may run over several lines) or a parenthesised list (likewise), each optionally followed
by ``<units>``, words broken over lines with a trailing ``-``, ``#`` and ``/* */`` comments, and a final
``End``. This module reads exactly that, keeping the line of every statement for messages, about a hundred
times faster than the general ``pvl`` package (``benchmarks/bench_networks.py``), which matters for networks
of many thousand points. Values stay text until asked for.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from os import PathLike

from ads40tri.errors import InputError

_TOKEN = re.compile(r"""
    (?P<space>\s+)
  | (?P<comment>\#[^\n]*|/\*.*?\*/)
  | (?P<quoted>"[^"]*"|'[^']*')
  | (?P<units><[^>]*>)
  | (?P<punct>[=(){},])
  | (?P<word>[^\s=(){},"'<>\#]+)
""", re.VERBOSE | re.DOTALL)
_BLOCK_KINDS = {"object": "end_object", "group": "end_group"}


@dataclass
class PvlBlock:
    """An ``Object`` or ``Group`` (or the whole document, kind ``""``): its statements in file order.

    Attributes
    ----------
    kind, name : str
        ``"Object"`` or ``"Group"`` as written, and the block's name (``"ControlPoint"``).
    line : int
        1-based line of the block's first statement.
    items : list of (str, str | list of str, int)
        Keywords with their values (lists for parenthesised values; quotes and units removed) and lines.
    blocks : list of PvlBlock
        Nested blocks in file order.
    """

    kind: str
    name: str
    line: int
    items: list[tuple[str, str | list[str], int]] = field(default_factory=list)
    blocks: list[PvlBlock] = field(default_factory=list)

    def children(self, name: str) -> list[PvlBlock]:
        """The nested blocks called ``name`` (case-insensitive), in file order."""
        return [b for b in self.blocks if b.name.lower() == name.lower()]

    def child(self, name: str) -> PvlBlock | None:
        """The first nested block called ``name`` (searching depth-first), or None."""
        for b in self.blocks:
            if b.name.lower() == name.lower():
                return b
            found = b.child(name)
            if found is not None:
                return found
        return None

    def value(self, key: str) -> str | list[str] | None:
        """The value of the first keyword ``key`` (case-insensitive), or None."""
        for k, v, _ in self.items:
            if k.lower() == key.lower():
                return v
        return None

    def line_of(self, key: str) -> int:
        """The line of keyword ``key`` (the block's line if absent)."""
        for k, _, line in self.items:
            if k.lower() == key.lower():
                return line
        return self.line


def _tokens(text: str, path: str) -> Iterator[tuple[str, str, int]]:
    line, pos = 1, 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise InputError(f"line {line}: cannot read PVL at {text[pos:pos + 20]!r}", path)
        kind = m.lastgroup or ""
        token = m.group()
        if kind not in ("space", "comment"):
            yield kind, token, line
        line += token.count("\n")
        pos = m.end()


def _joined(tokens: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    """Words broken over lines with a trailing ``-`` (ISIS's long unquoted values) joined again."""
    out: list[tuple[str, str, int]] = []
    for kind, token, line in tokens:
        if out and kind == "word" and out[-1][0] == "word" and out[-1][1].endswith("-") and line > out[-1][2]:
            out[-1] = ("word", out[-1][1][:-1] + token, out[-1][2])
        else:
            out.append((kind, token, line))
    return out


def _unquote(kind: str, token: str) -> str:
    return " ".join(token[1:-1].split()) if kind == "quoted" else token


class _Parser:
    def __init__(self, text: str, path: str) -> None:
        self.path = path
        self.tokens = _joined(list(_tokens(text, path)))
        self.i = 0

    def fail(self, line: int, expected: str) -> InputError:
        return InputError(f"line {line}: expected {expected}", self.path)

    def next(self, expected: str) -> tuple[str, str, int]:
        if self.i >= len(self.tokens):
            last = self.tokens[-1][2] if self.tokens else 1
            raise self.fail(last, f"{expected}, got the end of the file")
        token = self.tokens[self.i]
        self.i += 1
        return token

    def skip_units(self) -> None:
        if self.i < len(self.tokens) and self.tokens[self.i][0] == "units":
            self.i += 1

    def value(self) -> str | list[str]:
        kind, token, line = self.next("a value")
        if token in ("(", "{"):
            close, values = ")" if token == "(" else "}", []
            while True:
                kind, token, line = self.next(f"a value or {close!r}")
                if token == close:
                    break
                if token == ",":
                    continue
                if kind not in ("word", "quoted"):
                    raise self.fail(line, f"a list element, got {token!r}")
                values.append(_unquote(kind, token))
                self.skip_units()
            self.skip_units()
            return values
        if kind not in ("word", "quoted"):
            raise self.fail(line, f"a value, got {token!r}")
        self.skip_units()
        return _unquote(kind, token)

    def block(self, kind: str, name: str, line: int) -> PvlBlock:
        out = PvlBlock(kind, name, line)
        end = _BLOCK_KINDS.get(kind.lower(), "end")
        while self.i < len(self.tokens):
            tkind, key, kline = self.next("a keyword")
            lowered = key.lower()
            if lowered in ("end_object", "end_group", "end"):
                if lowered != end and not (lowered == "end" and end == "end"):
                    raise self.fail(kline, f"{end.title()} for {kind} {name!r} of line {line}, got {key!r}")
                return out
            if tkind != "word":
                raise self.fail(kline, f"a keyword, got {key!r}")
            _, eq, eline = self.next("'='")
            if eq != "=":
                raise self.fail(eline, f"'=' after {key!r}, got {eq!r}")
            if lowered in _BLOCK_KINDS:
                bkind, bname, _ = self.next("a block name")
                out.blocks.append(self.block(key, _unquote(bkind, bname), kline))
            else:
                out.items.append((key, self.value(), kline))
        if end != "end":
            raise self.fail(self.tokens[-1][2] if self.tokens else 1, f"{end.title()} for {kind} {name!r} of line "
                                                                      f"{line}, got the end of the file")
        return out


def parse_pvl(text: str, path: str | PathLike[str] = "<pvl>") -> PvlBlock:
    """The document ``text`` as a :class:`PvlBlock` of kind ``""`` (``path`` names it in messages).

    Raises
    ------
    InputError
        Text that is not PVL of this form, naming the file and the line.
    """
    return _Parser(text, str(path)).block("", "", 1)


__all__ = ["PvlBlock", "parse_pvl"]
