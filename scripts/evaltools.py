"""Shared by the README's table scripts (eval-report.py, ablation.py): run
`pedcast eval ... --format json`, remember every command for the README, and small
table helpers."""
import json
import subprocess
import sys
import time


class Runner:
    """Runs pedcast eval commands and keeps their command lines."""

    def __init__(self, binary):
        self.binary = binary
        self.commands = []

    def ev(self, *args):
        cmd = ["eval", *args, "--format", "json"]
        self.commands.append("pedcast " + " ".join(cmd))
        t0 = time.time()
        out = subprocess.run([self.binary, *cmd], check=True, capture_output=True, text=True).stdout
        print(f"{time.time() - t0:6.1f} s  pedcast {' '.join(cmd)}", file=sys.stderr)
        return json.loads(out)

    def block(self, start=0):
        """The commands since `start` as a fenced block."""
        return "```\n" + "\n".join(self.commands[start:]) + "\n```"


def mean(rows, key):
    vals = [r[key] for r in rows]
    return None if any(v is None for v in vals) else sum(vals) / len(vals)


def f(x, d=3):
    return "-" if x is None else f"{x:.{d}f}"


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def into_docs(name, script, text):
    """Writes `text` between the `<!-- NAME:begin -->` and `<!-- NAME:end -->` markers of
    whichever page holds them (scripts/readme-section.py), as made by `script`."""
    import os

    here = os.path.dirname(os.path.abspath(__file__))
    subprocess.run(
        [sys.executable, os.path.join(here, "readme-section.py"), name, script],
        input=text,
        text=True,
        check=True,
        cwd=os.path.join(here, ".."),
    )


def report(line, name, script):
    """Prints a benchmark's `line`, and with `--docs` on the command line also writes it
    into its page's `name` section ([`into_docs`])."""
    print(line)
    if "--docs" in sys.argv:
        into_docs(name, script, line)
