#!/usr/bin/env python3
"""Lists the C++ functions whose bodies are longer than a limit (STYLE.md: no function longer
than a screenful of steps).

  scripts/function_lengths.py [--max N] [--all] [PATH ...]

PATH: files or folders (default: core server tools, relative to the repository root); folders
are searched for .cc files. A function's length is the number of lines from its body's opening
brace to its closing brace, both included, so lambdas and local classes inside it count as part
of it. Prints `file:line: name: N lines` for each function over --max (default 150; with --all,
every function) and exits 1 if any is over the limit.

Python 3 standard library only: a small scanner, not a compiler. It blanks comments, string and
character literals and preprocessor lines, then reads the braces at namespace and class scope: a
brace after a parameter list (with optional qualifiers, a trailing return type or a constructor's
member initialisers) opens a function body; namespace, class, struct, union and extern "C" braces
are scopes it looks inside; any other brace there (an initialiser, an enum) is skipped.
"""

import argparse
import bisect
import os
import re
import sys

DEFAULT_PATHS = ["core", "server", "tools"]


def blank_non_code(text):
    """Returns text with comments, literals and preprocessor lines replaced by spaces (newlines
    kept, so offsets map to the same lines)."""
    out = list(text)
    n = len(text)
    i = 0
    line_start = True  # only whitespace since the last newline

    def blank(start, end):
        for k in range(start, end):
            if out[k] != "\n":
                out[k] = " "

    while i < n:
        c = text[i]
        if c == "\n":
            line_start = True
            i += 1
            continue
        if line_start and c == "#":
            # A preprocessor directive, with its backslash continuations (and comments in it).
            j = i
            while j < n and text[j] != "\n":
                if text[j] == "\\" and j + 1 < n and text[j + 1] == "\n":
                    j += 2
                    continue
                if text.startswith("/*", j):
                    end = text.find("*/", j + 2)
                    j = n if end < 0 else end + 2
                    continue
                j += 1
            blank(i, j)
            i = j
            continue
        if not c.isspace():
            line_start = False
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            blank(i, j)
            i = j
            continue
        if text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            blank(i, j)
            i = j
            continue
        if c == '"':
            # Raw string R"delim( ... )delim" (with an optional u8/u/U/L prefix).
            prefix = re.search(r"(?:\b|(?<=[^\w]))(?:u8|u|U|L)?R$", text[max(0, i - 3):i])
            if prefix:
                m = re.match(r'"([^()\\\s]{0,16})\(', text[i:])
                if m:
                    closing = ")" + m.group(1) + '"'
                    end = text.find(closing, i + len(m.group(0)))
                    end = n if end < 0 else end + len(closing)
                    blank(i + 1, end - 1)
                    i = end
                    continue
            j = i + 1
            while j < n and text[j] != '"' and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            blank(i + 1, min(j, n))
            i = j + 1
            continue
        if c == "'":
            # A digit separator (1'000'000, 0xFF'FF) or a character literal.
            k = i
            while k > 0 and (text[k - 1].isalnum() or text[k - 1] in "_'."):
                k -= 1
            if k < i and text[k].isdigit():
                i += 1
                continue
            j = i + 1
            while j < n and text[j] != "'" and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            blank(i + 1, min(j, n))
            i = j + 1
            continue
        i += 1
    return "".join(out)


def matching_brace(code, open_index):
    """Index of the brace that closes the one at open_index (len(code) if none)."""
    depth = 0
    for k in range(open_index, len(code)):
        if code[k] == "{":
            depth += 1
        elif code[k] == "}":
            depth -= 1
            if depth == 0:
                return k
    return len(code)


def strip_templates(head):
    """Removes `template <...>` prefixes (their `class`/`typename` are not class heads)."""
    while True:
        m = re.search(r"\btemplate\s*<", head)
        if not m:
            return head
        depth, k = 1, m.end()
        while k < len(head) and depth:
            depth += {"<": 1, ">": -1}.get(head[k], 0)
            k += 1
        head = head[: m.start()] + " " + head[k:]


def top_level(head):
    """head with everything inside parentheses removed (the parentheses kept)."""
    out, depth = [], 0
    for c in head:
        if c == ")":
            depth -= 1
        if depth == 0:
            out.append(c)
        if c == "(":
            depth += 1
    return "".join(out)


QUALIFIERS = re.compile(
    r"^(\s*(const|volatile|override|final|noexcept|mutable|try|&&|&|->\s*[\w:<>,\s*&]+))*\s*$")
SCOPE = re.compile(r"^\s*(namespace\b|extern\s*\"\s*\"|(?:[\w:\s]*\b)?(class|struct|union)\b)")


def classify(head):
    """What a `{` at namespace/class scope opens, given the text since the last statement:
    'scope', 'function', 'initializer' (skip it) or 'member-init' (a brace member initialiser
    inside a constructor's initialiser list: skip it and keep reading the head)."""
    head = strip_templates(head)
    flat = re.sub(r"\boperator\s*(\(\s*\)|[^\s(]+)", "operator_", top_level(head))
    flat = re.sub(r"\b(public|private|protected)\s*:(?!:)", " ", flat)
    if re.match(r"^\s*enum\b", flat):
        return "initializer"
    if SCOPE.match(flat) and "(" not in flat:
        return "scope"
    if "(" not in flat:
        return "initializer"
    # A constructor's member initialisers: `Name(...) [noexcept] : a_(x), b_{`.
    init = re.search(r"\)[\w\s&]*(?<!:):(?!:)", flat)
    if init:
        rest = flat[init.end():]
        if re.search(r"[\w>]\s*$", rest):
            return "member-init"
        return "function"
    if re.search(r"=(?!=)", flat.replace("operator_", "")):
        return "initializer"  # `auto x = f(...) {`, `int k = g({...})`
    tail = flat[flat.rfind(")") + 1:]
    if QUALIFIERS.match(tail):
        return "function"
    return "initializer"


def function_name(head):
    """The qualified name before the parameter list, for the report."""
    head = strip_templates(head)
    depth = 0
    for k, c in enumerate(head):
        if c == "(" and depth == 0:
            before = head[:k].rstrip()
            if re.search(r"\boperator\s*$", before):
                depth += 1
                continue
            m = re.search(r"((?:[\w~]+\s*(?:<[^;{}()]*>)?\s*::\s*)*(?:operator\s*\(\s*\)|operator\s*\S+|~?\w+))\s*$",
                          before)
            return re.sub(r"\s+", "", m.group(1)) if m else before.split()[-1] if before else "?"
        if c == "(":
            depth += 1
        elif c == ")":
            depth -= 1
    return "?"


def functions(code):
    """Yields (name, name_offset, open_offset, close_offset) of every function body at
    namespace or class scope."""
    i, n = 0, len(code)
    head_start = 0
    paren = 0
    scopes = []  # indices of open scope braces
    while i < n:
        c = code[i]
        if c == "(":
            paren += 1
        elif c == ")":
            paren = max(0, paren - 1)
        elif c == ";" and paren == 0:
            head_start = i + 1
        elif c == "}":
            if scopes:
                scopes.pop()
            head_start = i + 1
            paren = 0
        elif c == "{":
            if paren > 0:  # a default argument `= {}` inside a parameter list
                i = matching_brace(code, i) + 1
                continue
            head = code[head_start:i]
            kind = classify(head)
            if kind == "scope":
                scopes.append(i)
                head_start = i + 1
            elif kind == "function":
                close = matching_brace(code, i)
                name_at = head_start + len(head) - len(head.lstrip())
                yield function_name(head), name_at, i, close
                i = close + 1
                head_start = i
                continue
            else:  # initializer or member initialiser: skip, the statement goes on
                i = matching_brace(code, i) + 1
                continue
        i += 1


def line_of(code, offset, line_starts):

    return bisect.bisect_right(line_starts, offset)


def scan_file(path):
    with open(path, encoding="utf-8", errors="replace") as f:
        code = blank_non_code(f.read())
    line_starts = [0] + [k + 1 for k, c in enumerate(code) if c == "\n"]
    for name, name_at, open_at, close_at in functions(code):
        open_line = line_of(code, open_at, line_starts)
        close_line = line_of(code, close_at, line_starts)
        # The line the declaration's name is on (the head may start with `template <...>`).
        name_line = line_of(code, name_at, line_starts)
        m = re.search(re.escape(name.split("::")[-1]) if name != "?" else r"$",
                      code[name_at:open_at])
        if m:
            name_line = line_of(code, name_at + m.start(), line_starts)
        yield name, name_line, close_line - open_line + 1


def source_files(paths):
    for path in paths:
        if os.path.isfile(path):
            yield path
            continue
        for root, dirs, files in os.walk(path):
            dirs.sort()
            for name in sorted(files):
                if name.endswith(".cc"):
                    yield os.path.join(root, name)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="*", help="files or folders (default: core server tools)")
    parser.add_argument("--max", type=int, default=150,
                        help="longest allowed body, lines brace to brace (default 150)")
    parser.add_argument("--all", action="store_true", help="list every function")
    args = parser.parse_args()
    paths = args.paths
    if not paths:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        paths = [os.path.relpath(os.path.join(root, p)) for p in DEFAULT_PATHS]
    found = []
    count = 0
    for path in source_files(paths):
        for name, line, length in scan_file(path):
            count += 1
            if args.all or length > args.max:
                found.append((path, line, name, length))
    over = 0
    for path, line, name, length in found:
        over += length > args.max
        print(f"{path}:{line}: {name}: {length} lines")
    print(f"{over} of {count} functions over {args.max} lines", file=sys.stderr)
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
