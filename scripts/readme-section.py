#!/usr/bin/env python3
"""Replaces the section between <!-- NAME:begin --> and <!-- NAME:end --> with stdin, in
whichever of README.md and docs/*.md holds that marker:
`some-command | scripts/readme-section.py NAME "made by ..."`."""
import glob
import re
import sys

name, origin = sys.argv[1], sys.argv[2]
body = sys.stdin.read().rstrip("\n")
pages = [p for p in ["README.md"] + sorted(glob.glob("docs/*.md")) if f"<!-- {name}:begin" in open(p).read()]
if not pages:
    sys.exit(f"no page (README.md, docs/*.md) has a <!-- {name}:begin --> marker")
section = f"<!-- {name}:begin (made by {origin}) -->\n{body}\n<!-- {name}:end -->"
for page in pages:
    text = open(page).read()
    text = re.sub(rf"<!-- {name}:begin.*?<!-- {name}:end -->", lambda _: section, text, flags=re.S)
    open(page, "w").write(text)
