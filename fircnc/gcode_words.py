"""G-code words: a program's lines read as text, comments stripped, and each block cut into
words (letter, value, original text), with the errors naming the file, line and word. The only
I/O is reading the program file; what the words mean is :mod:`fircnc.gcode`'s.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator

from fircnc.errors import FircncError

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)")
_SIEMENS_VECTOR = re.compile(r"([ABC])3\s*=", re.IGNORECASE)
# Siemens addresses X=10, and X=AC(10) / X=IC(10) (absolute / incremental for this word only), C=DC(45)
_SIEMENS_ASSIGN = re.compile(r"=\s*(?:(AC|IC|DC|ACP|ACN)\s*\(\s*([^)]*?)\s*\)|([^\s]*))", re.IGNORECASE)
_SIEMENS_MODE_LETTERS = "XYZABC"
_SIEMENS_MODE = re.compile(r"=\s*(AC|IC|DC)\s*\(", re.IGNORECASE)
_SIEMENS_CALL = re.compile(r"(?:=\s*(?:AC|IC|DC|ACP|ACN)|CYCLE800)\s*$", re.IGNORECASE)  # its "(" is no comment
_SIEMENS_TOOL = re.compile(r'([TD])\s*=\s*(?:"[^"]*"|[+-]?(?:\d+\.?\d*|\.\d+))(?=\s|$)', re.IGNORECASE)  # T="BALL6"
# a block of plain words only (letter, number; no O, keyword, Siemens vector or parameter):
# read by one regex, the same words the general loop of tokenize() reads
_SIMPLE_WORD = re.compile(r"([A-NP-Za-np-z]) *([+-]?(?:\d+\.?\d*|\.\d+))")
_SIMPLE_BLOCK = re.compile(r"(?:\s*[A-NP-Za-np-z] *[+-]?(?:\d+\.?\d*|\.\d+))*\s*")
# Siemens words for the controller's own transformation, smoothing and compressors: fircnc plans
# the tool tip and axis itself (TCP as with TRAORI), so they are accepted and counted, not applied
_SIEMENS_KEYWORDS = {"TRAORI", "TRAFOOF", "ORIWKS", "ORIMKS", "ORIAXES", "ORIVECT", "ORICONCW", "ORICONCCW",
                     "SOFT", "BRISK", "FFWON", "FFWOF", "COMPCAD", "COMPCURV", "COMPSURF", "COMPOF", "CYCLE832",
                     "UPATH", "SPATH"}
_KEYWORD = re.compile(r"([A-Za-z_]{2}[A-Za-z_0-9]*)\s*(\([^)]*\))?(?=\s|$)")
_HEIDENHAIN = re.compile(r"\d+\s+(?:BEGIN PGM|END PGM|BLK FORM|TOOL CALL|L |LN |CC |CR |CT |C |CYCL DEF|FN )",
                         re.IGNORECASE)  # a numbered Klartext block
_PROGRAM_NUMBER = re.compile(r"[oO]\s*\d+")  # a program number alone on its line (not a subroutine)


def siemens_mode(text: str) -> str | None:
    """The mode a Siemens address gives its own word (``X=AC(5)``: "AC", "IC" or "DC",
    upper-case), None for a plain word."""
    mode = _SIEMENS_MODE.search(text) if "=" in text else None
    return None if mode is None else mode.group(1).upper()


def tokenize(text: str, where: str, line: int) -> list[tuple[str, float, str]]:
    """Words of one block as (letter, value, original text); comments already removed.

    Siemens tool-vector words ``A3=``, ``B3=``, ``C3=`` come back as I, J, K.
    """
    if _SIMPLE_BLOCK.fullmatch(text):
        return [(word[1].upper(), float(word[2]), word[0]) for word in _SIMPLE_WORD.finditer(text)]
    return _tokenize_general(text, where, line)


def _tokenize_general(text: str, where: str, line: int) -> list[tuple[str, float, str]]:
    """:func:`tokenize` one character at a time: every word kind, and the errors."""
    words = []
    pos, n = 0, len(text)
    while pos < n:
        ch = text[pos]
        if ch.isspace():
            pos += 1
            continue
        if ch == "#":
            raise FircncError(f"{text[pos:].split()[0]!r}: parameters (#) are not supported", where, line)
        keyword = _KEYWORD.match(text, pos) if ch.isalpha() and pos + 1 < n and (
            text[pos + 1].isalpha() or text[pos + 1] == "_") else None
        if keyword and keyword.group(1).upper() == "CYCLE800":
            words.append(("CYCLE800", 0.0, keyword.group(0)))
            pos = keyword.end()
            continue
        if keyword:
            name = keyword.group(1).upper()
            if name not in _SIEMENS_KEYWORDS:
                raise FircncError(f"{keyword.group(0)!r}: unknown word", where, line)
            words.append(("KEYWORD", 0.0, name))
            pos = keyword.end()
            continue
        if ch in "oO" and not words and _PROGRAM_NUMBER.fullmatch(text[pos:].strip()):
            words.append(("O", float(text[pos + 1:].strip()), text[pos:].strip()))  # Fanuc/Haas O1234
            break
        if ch in "oO":
            raise FircncError(f"{text[pos:].split()[0]!r}: O-word subroutines are not supported", where, line)
        if not ch.isalpha():
            if _HEIDENHAIN.match(text):
                raise FircncError(f"{text[:40]!r}: Heidenhain conversational (Klartext) is not read: fircnc reads "
                                  f"RS274/ISO G-code (post the program for a Fanuc, Siemens or LinuxCNC control)",
                                  where, line)
            raise FircncError(f"unexpected {text[pos:].split()[0]!r}: a word is a letter and a number", where, line)
        tool = _SIEMENS_TOOL.match(text, pos)
        if tool:  # a tool by name or number, ignored like T and D words
            words.append((tool.group(1).upper(), 0.0, tool.group(0)))
            pos = tool.end()
            continue
        siemens = _SIEMENS_VECTOR.match(text, pos)
        if siemens:
            letter = "IJK"["ABC".index(siemens.group(1).upper())]
            start, pos = pos, siemens.end()
        else:
            letter, start, pos = ch.upper(), pos, pos + 1
        while pos < n and text[pos] == " ":
            pos += 1
        if not siemens and pos < n and text[pos] == "=":
            words.append(_siemens_address(letter, text, start, pos, where, line))
            pos = _SIEMENS_ASSIGN.match(text, pos).end()
            continue
        number = _NUMBER.match(text, pos)
        end = number.end() if number else pos
        while end < n and not text[end].isspace() and not text[end].isalpha():
            end += 1
        original = text[start:end].strip()
        if number is None or number.end() != end:
            raise FircncError(f"{original!r}: {letter} needs a number", where, line)
        words.append((letter, float(number.group()), original))
        pos = end
    return words


def _siemens_address(letter: str, text: str, start: int, at: int, where: str, line: int) -> tuple[str, float, str]:
    """A Siemens address ``X=10``, or on an axis ``X=AC(10)`` / ``X=IC(10)`` (absolute /
    incremental for this word, whatever G90/G91 says) and ``C=DC(45)`` (absolute by the short
    way, as fircnc turns an endless axis anyway): the word as (letter, value, original text),
    the mode kept in the text (see :func:`_word_incremental`)."""
    match = _SIEMENS_ASSIGN.match(text, at)
    mode, inner, plain = match.group(1), match.group(2), match.group(3)
    original = text[start:match.end()]
    number = (inner if mode else plain) or ""
    if mode and letter not in _SIEMENS_MODE_LETTERS:
        raise FircncError(f"{original!r}: {mode.upper()}() belongs with the axes {', '.join(_SIEMENS_MODE_LETTERS)}",
                          where, line)
    if mode and mode.upper() in ("ACP", "ACN"):
        raise FircncError(f"{original!r}: {mode.upper()} (a direction of turn) is not supported: an endless axis "
                          f"turns the short way, a limited one as programmed", where, line)
    if not _NUMBER.fullmatch(number):
        raise FircncError(f"{original!r}: {letter} needs a number"
                          + (" (expressions and variables are not read)" if number else ""), where, line)
    return letter, float(number), original


def strip_comments(raw: str, where: str, line: int) -> str:
    """A block's text without its comments: ``( ... )`` (nested), and all after ``;``; the
    parentheses of a Siemens ``X=IC(5)`` or ``CYCLE800(...)`` are kept. An unclosed ``(`` is
    an error naming the line."""
    if "(" not in raw and ";" not in raw:
        return raw.strip()
    out, depth, call = [], 0, False
    for ch in raw:
        if depth:
            depth += ch == "("
            depth -= ch == ")"
        elif call:  # inside Siemens X=IC(...): not a comment
            out.append(ch)
            call = ch != ")"
        elif ch == "(" and _SIEMENS_CALL.search("".join(out[-10:])):
            out.append(ch)
            call = True
        elif ch == "(":
            depth = 1
        elif ch == ";":
            break
        else:
            out.append(ch)
    if depth:
        raise FircncError("comment '(' is not closed on this line", where, line)
    return "".join(out).strip()


def read_lines(path: Path) -> Iterator[tuple[int, str]]:
    """Stream (line number, text) of a program; names the file when it is missing or not text."""
    where = str(path)
    try:
        handle = open(path, "rb")
    except FileNotFoundError:
        raise FircncError("no such file", where) from None
    except IsADirectoryError:
        raise FircncError("is a directory, not a program", where) from None
    except OSError as exc:
        raise FircncError(f"cannot read: {exc.strerror}", where) from None
    with handle:
        for number, raw in enumerate(handle, start=1):
            if b"\0" in raw:
                raise FircncError("not a text file (NUL byte)", where, number)
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                try:
                    text = raw.decode("latin-1")
                except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes any byte
                    raise FircncError("not a text file", where, number) from None
            yield number, text.rstrip("\r\n")


_WRITTEN_FOR = re.compile(r"fircnc: machines ([\w\- ]+)\)")


def written_for(path: Path) -> list[str] | None:
    """The machines a program says it is written for, in a comment ``( fircnc: machines a b )``
    (the bundled samples' header), or None where it names none: for every machine."""
    found = _WRITTEN_FOR.search(Path(path).read_text(errors="replace"))
    return None if found is None else found.group(1).split()
