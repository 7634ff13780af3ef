#!/usr/bin/env python3
"""Checks the shape of the house (docs/architecture.md §1): which top-level rooms of
src/ import which, and how long the functions are.

  * Imports: a room is a top-level module of src/ (a file `src/x.rs` or a folder `src/x/`).
    Room A imports room B when code in A names `crate::B` (a `use` or a path). Comments and
    test code (`#[cfg(test)]` items, `tests.rs` files) are left out: tests may build their
    fixtures with any room (a rig's test loads a shipped profile through `config`) without
    making the rooms depend on each other. Two rooms that import each other fail the check;
    every longer cycle is listed too (it fails as well).
  * Length: every `fn` outside test code (a `#[cfg(test)]` module, a `tests.rs` file) is
    measured from its `fn` line to its closing brace; longer than MAX_LINES fails. The
    body is found by scanning the signature's brackets (`signature_end`): a `;` inside
    `[f64; 2]`, `impl Fn(&str) -> [u8; 4]` or `Foo<{ N + 1 }>` is part of the signature,
    only one at bracket depth 0 ends a declaration without a body (a trait method).

Usage: scripts/check-house.py [--max-lines N] [--graph]
       (from anywhere; --graph prints each room's imports)
Exit 0 when the house is in shape, 1 otherwise.
"""

import argparse
import re
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"
ENTRY = {"lib", "main"}

# The house (docs/architecture.md §1): each room, what it is for, and the rooms it may import.
# A room importing one not listed fails the check, so this table and the code agree.
HOUSE = {
    "text": ("text for people: an error and its causes on one line, terminal escapes removed", []),
    "geometry": ("screw theory: twists, Adjoint, exponentials; the two-joint chain (FK, IK)", []),
    "scene": ("feature sets: points, seeded clouds, tori, patched walls", ["geometry"]),
    "controller": ("the virtual model: springs, penalties, policies, tuning, joint-space dynamics", ["geometry"]),
    "record": ("MCAP: messages and schemas, topics, the run header, writer, reader, recovery", ["text"]),
    "recorded": ("a recording's configuration read back: gaze.config's versioned layout as types", ["controller", "record"]),
    "plan": ("which runs a command makes, their file names, no overwriting, atomic writes, pacing", []),
    "live_view": ("the Foxglove live view: a recording's channels served over WebSocket as it records", ["record"]),
    "perception": ("camera models, tracker, IMU, rendering, stereo VO", ["geometry", "scene"]),
    "profile": ("the rig as validated data: pan-tilt unit, rail rig, servo bus, control tables, ROS and live settings", ["controller", "perception"]),
    "rig": ("the Rig trait; the simulated and Dynamixel rigs, Protocol 2.0, the emulator, check-rig", ["controller", "profile", "record"]),
    "study": ("the chapter-4 studies and their recording", ["controller", "geometry", "record", "scene"]),
    "experiment": ("the rail experiment: motion plan, schedule, loop, perceivers, recording, replay, the run's session", ["controller", "geometry", "perception", "profile", "record", "recorded", "rig", "scene"]),
    "ros": ("the ROS 1 bridge (TCPROS, ROVIO's cloud) and live perception through it: ROVIO's, or gaze's own on the cameras' images", ["controller", "experiment", "perception", "profile", "record"]),
    "analysis": ("ground truth, trajectory metrics as evo, tables, plots, reports, comparisons", ["controller", "geometry", "plan", "profile", "record", "recorded"]),
    "config": ("files (TOML) into the validated types; no domain room imports it", ["controller", "experiment", "geometry", "perception", "profile", "record", "rig", "scene", "study"]),
    "reprocess": ("a recording's perception again (gaze's own, or a ROS 1 bag's): its configuration rebuilt with new settings, its images tracked open loop", ["config", "controller", "experiment", "perception", "profile", "record", "recorded"]),
    "sweep": ("a sweep's tasks: the plan, one task's run, the local pool, results and summary, Slurm arrays", ["analysis", "config", "experiment", "plan", "record", "reprocess", "study", "text"]),
    "commands": ("one file per subcommand: parse, call the library, print", None),
}


def strip(text):
    """The code with comments, strings and char literals blanked (newlines kept)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:i + 10]) and raw_string_starts(text, i):
            hashes = re.match(r'r(#*)"', text[i:]).group(1)
            end = text.find('"' + hashes, i + 2 + len(hashes))
            end = n if end < 0 else end + 1 + len(hashes)
            out.append('""' + "\n" * text.count("\n", i, end))
            i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'":
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", text[i:i + 12])
            if m:
                out.append("' '")
                i += len(m.group(0))
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def is_ident(c):
    return c.isalnum() or c == "_"


def raw_string_starts(text, i):
    """Whether the `r` at `i` opens a raw string: `r"`, or `br"`/`cr"` (a byte or C string),
    not the end of an identifier such as `for"`."""
    if i == 0 or not is_ident(text[i - 1]):
        return True
    return text[i - 1] in "bc" and (i == 1 or not is_ident(text[i - 2]))


def rooms():
    found = {}
    for p in sorted(SRC.iterdir()):
        if p.is_dir():
            found[p.name] = sorted(p.rglob("*.rs"))
        elif p.suffix == ".rs" and p.stem not in ENTRY:
            found[p.stem] = [p]
    return found


# A `#[cfg(test)]` item: further attributes, a visibility and qualifiers may come between.
TEST_ITEM = re.compile(
    r"#\[cfg\(test\)\]\s*(#\[[^\]]*\]\s*)*(pub(\([^)]*\))?\s+)?((const|async|unsafe)\s+)*(mod|fn|impl)\b")
FN = re.compile(r"\bfn\s+([A-Za-z_][A-Za-z0-9_]*)")
CLOSER = {")": "(", "]": "[", ">": "<", "}": "{"}


def signature_end(code, at):
    """The index of the `{` that opens the body of the item whose signature starts at `at`,
    or None when the signature ends with a `;` (a trait method or an extern fn without a
    body, `mod x;`). `code` is stripped (no comments or strings).

    Only a `{` or `;` at bracket depth 0 of the signature counts: one inside `()`, `[]` or
    `<>` belongs to it (`[f64; 2]`, `Result<[f64; 3], E>`, `impl Fn(&str) -> [u8; 4]`,
    `Point { x, y }: Point`, `Foo<{ N + 1 }>`). The `>` of `->` and `=>` closes nothing;
    inside braces nested in the signature (a const argument) only braces count, since a
    `<` there compares."""
    stack = []
    k, n = at, len(code)
    while k < n:
        c = code[k]
        if c in "-=" and code.startswith(">", k + 1):
            k += 2
            continue
        if stack and stack[-1] == "{":
            if c == "{":
                stack.append(c)
            elif c == "}":
                stack.pop()
        elif c in "([<":
            stack.append(c)
        elif c == "{":
            if not stack:
                return k
            stack.append(c)
        elif c in ")]":
            # An unclosed `<` before it compared (it opened nothing): drop it.
            while stack and stack[-1] == "<":
                stack.pop()
            if stack and stack[-1] == CLOSER[c]:
                stack.pop()
        elif c == ">":
            if stack and stack[-1] == "<":
                stack.pop()
        elif c == ";" and not stack:
            return None
        k += 1
    return None


def test_spans(code):
    """Line ranges of `#[cfg(test)]` items (modules, functions, impl blocks)."""
    spans = []
    for m in TEST_ITEM.finditer(code):
        start = signature_end(code, m.end())
        if start is None:  # `mod tests;`: out of line (a `tests.rs` is left out by its name)
            continue
        end = match_brace(code, start)
        spans.append((code.count("\n", 0, m.start()), code.count("\n", 0, end)))
    return spans


def match_brace(code, open_at):
    depth = 0
    for j in range(open_at, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code) - 1


def long_functions(path, code, max_lines):
    tests = test_spans(code)
    found = []
    for m in FN.finditer(code):
        line = code.count("\n", 0, m.start())
        if any(a <= line <= b for a, b in tests):
            continue
        body = signature_end(code, m.end())
        if body is None:  # no body: a trait method, an extern fn
            continue
        end = match_brace(code, body)
        lines = code.count("\n", m.start(), end) + 1
        if lines > max_lines:
            found.append((path, line + 1, m.group(1), lines))
    return found


def cycles(graph):
    """Strongly connected components with more than one room (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-lines", type=int, default=150)
    parser.add_argument("--graph", action="store_true")
    parser.add_argument("--table", action="store_true", help="print the house as a Markdown table")
    args = parser.parse_args()

    house = rooms()
    graph = {r: set() for r in house}
    evidence = {}
    long = []
    for room, files in house.items():
        for path in files:
            code = strip(path.read_text())
            if path.name == "tests.rs":
                continue
            lines = code.split("\n")
            for a, b in test_spans(code):
                for k in range(a, b + 1):
                    lines[k] = ""
            production = "\n".join(lines)
            for m in re.finditer(r"\bcrate::([a-z_][a-z0-9_]*)", production):
                other = m.group(1)
                if other in house and other != room:
                    graph[room].add(other)
                    line = production.count("\n", 0, m.start()) + 1
                    evidence.setdefault((room, other), f"{path.relative_to(SRC.parent)}:{line}")
            long += long_functions(path.relative_to(SRC.parent), code, args.max_lines)

    ok = True
    if args.table:
        print("| room | purpose | may import |")
        print("|---|---|---|")
        for room, (purpose, allowed) in HOUSE.items():
            may = "everything" if allowed is None else ", ".join(f"`{a}`" for a in allowed) or "—"
            print(f"| `{room}` | {purpose} | {may} |")
        return 0
    for room in sorted(graph):
        if room not in HOUSE:
            ok = False
            print(f"room {room} is not in the house table (scripts/check-house.py HOUSE)")
            continue
        allowed = HOUSE[room][1]
        for other in sorted(graph[room]):
            if allowed is not None and other not in allowed:
                ok = False
                print(f"{room} imports {other} ({evidence[(room, other)]}), which the house table does not allow")
    if args.graph:
        for room in sorted(graph):
            print(f"{room:12} imports {', '.join(sorted(graph[room])) or '-'}")
    for a in sorted(graph):
        for b in sorted(graph[a]):
            if a < b and a in graph[b]:
                ok = False
                print(f"rooms import each other: {a} ({evidence[(a, b)]}) and {b} ({evidence[(b, a)]})")
    for comp in cycles(graph):
        if len(comp) > 2:
            ok = False
            print(f"import cycle through: {', '.join(comp)}")
    for path, line, name, lines in long:
        ok = False
        print(f"{path}:{line}: fn {name} is {lines} lines (at most {args.max_lines})")
    print(f"check-house: {len(house)} rooms, {sum(len(v) for v in graph.values())} imports, "
          f"{len(long)} functions over {args.max_lines} lines: {'ok' if ok else 'not ok'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
