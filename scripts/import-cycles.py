#!/usr/bin/env python3
"""The import graph of src/ by module file, and its cycles (strongly connected
components of more than one file): `scripts/import-cycles.py [--edges]`. A file imports
another when it names a path into it (`crate::a::b`, `super::x`), tests left out. Also
checks the layer order that lib.rs's doc list gives (a module imports only those listed
before it): each import against it is printed, and fails the run as a cycle does. And
the front ends: nothing outside src/cli (and main.rs, which runs it) imports `cli`, the
Python bindings (python/src, `pedcast::...`) included: a front end builds on the
library, never on another front end."""
import os
import re
import sys

root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")
files = {}
for d, _, names in os.walk(root):
    for n in names:
        if n.endswith(".rs"):
            p = os.path.relpath(os.path.join(d, n), root)
            parts = p[:-3].split(os.sep)
            if parts[-1] == "mod":
                parts = parts[:-1]
            if parts in (["lib"], ["main"]):
                parts = []
            files[tuple(parts)] = p


def resolve(path):
    """The longest module prefix of `path` that is a file."""
    for i in range(len(path), 0, -1):
        if tuple(path[:i]) in files:
            return tuple(path[:i])
    return None


edges = {m: set() for m in files}
for mod, p in files.items():
    text = open(os.path.join(root, p)).read()
    text = text.split("#[cfg(test)]")[0]
    text = re.sub(r"//.*", "", text)
    is_dir_mod = p.endswith("mod.rs") or p == "lib.rs"
    here = list(mod) if is_dir_mod else list(mod[:-1])
    for m in re.finditer(r"\b(crate|super)((?:::[a-z_][a-z0-9_]*)+)", text):
        segs = m.group(2).split("::")[1:]
        if m.group(1) == "crate":
            target = segs
        else:
            base = here[:-1] if is_dir_mod else here
            target = list(base) + segs
        # `use super::{a, b}` forms
        t = resolve(target)
        if t is not None and t != mod and t != ():
            edges[mod].add(t)
    for m in re.finditer(r"\b(crate|super)::\{([^}]*)\}", text):
        base = [] if m.group(1) == "crate" else (here[:-1] if is_dir_mod else here)
        for item in m.group(2).split(","):
            item = item.strip().split("::")
            t = resolve(list(base) + [s for s in item if re.match(r"^[a-z_][a-z0-9_]*$", s)])
            if t is not None and t != mod and t != ():
                edges[mod].add(t)

# Tarjan's strongly connected components.
index, low, stack, on, sccs = {}, {}, [], set(), []
sys.setrecursionlimit(10000)


def visit(v):
    index[v] = low[v] = len(index)
    stack.append(v)
    on.add(v)
    for w in edges[v]:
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
        sccs.append(comp)


for v in edges:
    if v not in index:
        visit(v)
name = lambda m: "::".join(m) or "crate"
if "--edges" in sys.argv:
    for v in sorted(edges):
        print(name(v), "->", ", ".join(sorted(name(w) for w in edges[v])))
cycles = [sorted(name(m) for m in c) for c in sccs if len(c) > 1]
for c in cycles:
    print("cycle:", " <-> ".join(c))
print(f"{len(cycles)} import cycle(s) among {len(files)} files")
# The layers of lib.rs's doc list, bottom up: "//! - [`a`], [`b`]: ..." (one layer a line).
layer = {}
listed = [l for l in open(os.path.join(root, "lib.rs")) if l.startswith("//! - ")]
for k, line in enumerate(listed):
    for m in re.findall(r"\[`(\w+)`\]", line.split(":")[0]):
        layer[m] = k
against = sorted(
    (name(v), name(w))
    for v in edges
    for w in edges[v]
    if v and w and v[0] in layer and w[0] in layer and layer[w[0]] > layer[v[0]]
)
for v, w in against:
    print(f"against lib.rs's layer order: {v} imports {w}")
print(f"{len(against)} import(s) against the layer order of lib.rs ({len(layer)} modules listed)")
# Front ends on the library only.
into_cli = sorted(name(v) for v in edges if v and v[0] != "cli" and ("cli",) in edges[v])
python_root = os.path.join(root, "..", "python", "src")
for d, _, names in os.walk(python_root):
    for n in names:
        if n.endswith(".rs"):
            text = re.sub(r"//.*", "", open(os.path.join(d, n)).read())
            if re.search(r"\bpedcast::cli\b", text):
                into_cli.append("python/" + os.path.relpath(os.path.join(d, n), os.path.join(root, "..", "python")))
for v in into_cli:
    print(f"a front end reached from outside src/cli: {v} imports cli")
print(f"{len(into_cli)} import(s) of cli from outside it (src and python/src)")
sys.exit(1 if cycles or against or into_cli else 0)
