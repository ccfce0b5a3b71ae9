#!/usr/bin/env python3
"""Replaces the README section between <!-- NAME:begin --> and <!-- NAME:end --> with
stdin: `some-command | scripts/readme-section.py NAME "made by ..."`."""
import re
import sys

name, origin = sys.argv[1], sys.argv[2]
body = sys.stdin.read().rstrip("\n")
text = open("README.md").read()
if f"<!-- {name}:begin" not in text:
    sys.exit(f"README.md has no <!-- {name}:begin --> marker")
section = f"<!-- {name}:begin (made by {origin}) -->\n{body}\n<!-- {name}:end -->"
text = re.sub(rf"<!-- {name}:begin.*?<!-- {name}:end -->", lambda _: section, text, flags=re.S)
open("README.md", "w").write(text)
