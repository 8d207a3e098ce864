"""Run the commands of a documentation page and keep its printed outputs true.

    python scripts/run_docs.py                     # check README.md and docs/tutorial/*.md
    python scripts/run_docs.py --write PAGE ...    # run PAGE's commands, rewrite its output blocks
    python scripts/run_docs.py --check PAGE ...    # exit 1 naming the page and the block that differs

A page is run as a newcomer would follow it: every line of every ```sh block, literally, through
bash, in one fresh empty folder per page, with the venv's `epsrig` first on PATH. Shell variables
set on a line (`E=rig.sim.effects...`) hold for the lines after it. A line that exits non-zero
stops the page with its output.

A fenced block with no language right after a ```sh block (only blank lines between) is that
block's printed output: what its last command wrote to stdout and stderr, in order. Directives are
HTML comments, invisible on the rendered page, on the line before the block they apply to:

    <!-- docs: skip WHY -->                      a ```sh block that is not run (say why)
    <!-- docs: output match=REGEX drop=REGEX head=N width=W -->
                                                 the output block keeps the lines that match the
                                                 first REGEX and not the second (Python `re.search`;
                                                 drop what differs from run to run: a time stamp),
                                                 the first N of them, each cut to W characters with
                                                 " ..." (default: all lines, 100); expect="TEXT":
                                                 the run must print TEXT (a verdict the prose
                                                 promises), else the page is wrong, not stale
    <!-- docs: tolerance X % -->                  once per page: how far a figure may differ

`--check` compares the page's outputs with a fresh run: the text between the numbers must be the
same (runs of blanks count as one, so a wider figure may shift a column), and each number may
differ by X % of its value or by one unit of its last printed digit, whichever is larger.
"""

from __future__ import annotations

import argparse
import itertools
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs" / "tutorial").glob("*.md"))]
WIDTH = 100
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)
DIRECTIVE = re.compile(r"<!--\s*docs:\s*(.*?)\s*-->\s*\Z", re.S)
TOLERANCE = re.compile(r"<!--\s*docs:\s*tolerance\s+([0-9.]+)\s*%\s*-->")
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=\S*$")


@dataclass
class Block:
    start: int  # offsets of the body in the page text
    end: int
    lang: str
    body: str
    directive: str = ""
    output_of: Block | None = None  # an output block: the sh block it shows
    options: dict = field(default_factory=dict)


@dataclass
class Command:
    line: str
    code: int
    output: str
    seconds: float  # wall clock
    cpu: float  # user + system of the command's processes


def _child_cpu() -> float:
    t = os.times()
    return t.children_user + t.children_system


def parse(text: str) -> list[Block]:
    """The fenced blocks of a page, with their directives and which sh block an output shows."""
    blocks: list[Block] = []
    prev_end = 0
    for m in FENCE.finditer(text):
        gap = text[prev_end:m.start()]
        d = DIRECTIVE.search(gap)
        b = Block(m.start(2), m.end(2), m.group(1).strip(), m.group(2), d.group(1) if d else "")
        bare_gap = DIRECTIVE.sub("", gap).strip() == ""
        if not b.lang and blocks and blocks[-1].lang == "sh" and bare_gap:
            b.output_of = blocks[-1]
            b.options = _output_options(b.directive)
        blocks.append(b)
        prev_end = m.end()
    return blocks


def _output_options(directive: str) -> dict:
    if not directive:
        return {}
    if not directive.startswith("output"):
        raise ValueError(f"an output block takes '<!-- docs: output ... -->', not {directive!r}")
    opts = dict(re.findall(r"(\w+)=(\"[^\"]*\"|\S+)", directive))
    return {k: v.strip('"') for k, v in opts.items()}


def tolerance(text: str) -> float:
    m = TOLERANCE.search(text)
    return float(m.group(1)) / 100.0 if m else 0.0


def commands(block: Block) -> list[str]:
    """The command lines of a sh block (continuations joined; blank and comment lines dropped)."""
    lines, cur = [], ""
    for raw in block.body.splitlines():
        cur += raw
        if cur.endswith("\\"):
            cur = cur[:-1] + " "
            continue
        if cur.strip() and not cur.lstrip().startswith("#"):
            lines.append(cur.strip())
        cur = ""
    return lines


def environment() -> dict:
    """The newcomer's shell: the venv's bin first on PATH, output unbuffered so that stdout and
    stderr interleave as on a terminal, and no epsrig settings from the caller's shell."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("EPSRIG_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.update(PYTHONUNBUFFERED="1", COLUMNS=str(WIDTH), TERM="dumb", NO_COLOR="1")
    return env


def run_page(page: Path, folder: Path, log=None) -> dict[int, list[Command]]:
    """Run every sh block of `page` in `folder`; {block index: its commands}. Stops (RuntimeError)
    at the first command that fails."""
    blocks = parse(page.read_text())
    env, prelude, done = environment(), [], {}
    for i, b in enumerate(blocks):
        if b.lang != "sh" or b.directive.startswith("skip"):
            continue
        done[i] = []
        for line in commands(b):
            if ASSIGNMENT.match(line):
                prelude.append(line)
                continue
            t0, c0 = time.perf_counter(), _child_cpu()
            script = "\n".join(["set -o pipefail", *prelude, line])
            p = subprocess.run(["bash", "-c", script], cwd=folder, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
            out = p.stdout.replace(f"{folder}/", "").replace(str(folder), ".")
            cmd = Command(line, p.returncode, out, time.perf_counter() - t0, _child_cpu() - c0)
            done[i].append(cmd)
            if log:
                log(f"{page.name}: {cmd.seconds:6.1f} s wall {cmd.cpu:6.1f} s cpu  exit {cmd.code}  {line}")
            if cmd.code != 0:
                raise RuntimeError(f"{page.relative_to(ROOT)}: `{line}` exited {cmd.code}:\n{out[-3000:]}")
    return done


def render(block: Block, output: str) -> str:
    """What an output block shows of a command's output, by its directive."""
    width = int(block.options.get("width", WIDTH))
    lines = [ln.rstrip() for ln in output.splitlines()]
    if "match" in block.options:
        lines = [ln for ln in lines if re.search(block.options["match"], ln)]
    if "drop" in block.options:
        lines = [ln for ln in lines if not re.search(block.options["drop"], ln)]
    if "head" in block.options:
        lines = lines[:int(block.options["head"])]
    lines = [ln if len(ln) <= width else ln[:width - 4].rstrip() + " ..." for ln in lines]
    return "\n".join(lines) + "\n"


def fresh_outputs(page: Path, folder: Path, log=None) -> list[tuple[Block, str]]:
    """Each output block of `page` with what a fresh run prints for it. A run that does not print
    what a block's `expect=` promises raises ValueError: no rewrite can make that page true."""
    blocks = parse(page.read_text())
    done = run_page(page, folder, log)
    out = []
    for b in blocks:
        if b.output_of is None:
            continue
        ran = done.get(blocks.index(b.output_of))
        if not ran:
            raise ValueError(f"{page.relative_to(ROOT)}: an output block follows a sh block that is not run")
        fresh = render(b, ran[-1].output)
        if "expect" in b.options and b.options["expect"] not in fresh:
            raise ValueError(f"{page.relative_to(ROOT)}: `{ran[-1].line}` does not print "
                             f"{b.options['expect']!r}, which the page promises:\n{fresh}")
        out.append((b, fresh))
    return out


def _last_digit(token: str) -> float:
    mant, _, exp = token.lower().partition("e")
    decimals = len(mant.split(".", 1)[1]) if "." in mant else 0
    return 10.0 ** (int(exp or 0) - decimals)


def differences(shown: str, fresh: str, rtol: float) -> list[str]:
    """Where `fresh` differs from `shown` beyond the tolerance (see the module docstring)."""

    def split(s: str):
        return [" ".join(t.split()) for t in NUMBER.split(s)], NUMBER.findall(s)

    (t_shown, n_shown), (t_fresh, n_fresh) = split(shown), split(fresh)
    if t_shown != t_fresh:
        for a, b in itertools.zip_longest(shown.splitlines(), fresh.splitlines(), fillvalue=""):
            if split(a)[0] != split(b)[0]:
                return [f"text differs: page {a.strip()!r}, run {b.strip()!r}"]
        return ["text differs (the run printed other lines)"]
    bad = []
    for a, b in zip(n_shown, n_fresh, strict=True):  # the same text between them: as many numbers
        if abs(float(a) - float(b)) > max(rtol * abs(float(b)), _last_digit(a) * 1.000001):
            bad.append(f"page {a}, run {b}")
    return bad


def check(page: Path, folder: Path, log=None) -> list[str]:
    """The output blocks of `page` that a fresh run does not reproduce within its tolerance."""
    text, rtol = page.read_text(), tolerance(page.read_text())
    problems = []
    for b, fresh in fresh_outputs(page, folder, log):
        line = text.count("\n", 0, b.start) + 1
        for d in differences(b.body, fresh, rtol):
            problems.append(f"{page.relative_to(ROOT)}:{line}: {d}")
    return problems


def write(page: Path, folder: Path, log=None) -> bool:
    """Rewrite `page`'s output blocks with a fresh run; True when something changed."""
    text = page.read_text()
    new = text
    for b, fresh in sorted(fresh_outputs(page, folder, log), key=lambda bf: -bf[0].start):
        new = new[:b.start] + fresh + new[b.end:]
    if new != text:
        page.write_text(new)
    return new != text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pages", nargs="*", type=Path, help="pages to run (default: README.md, docs/tutorial/*.md)")
    ap.add_argument("--write", action="store_true", help="rewrite the output blocks from a fresh run")
    ap.add_argument("--check", action="store_true", help="only compare (the default)")
    ap.add_argument("--keep", type=Path, metavar="DIR", help="run in DIR/<page stem> and keep what the runs write")
    args = ap.parse_args(argv)
    failed = 0

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    for page in [p.resolve() for p in args.pages] or PAGES:
        with tempfile.TemporaryDirectory(prefix=f"docs-{page.stem}-") as tmp:
            folder = Path(tmp)
            if args.keep:
                folder = args.keep.resolve() / page.stem
                folder.mkdir(parents=True, exist_ok=False)
            try:  # a page whose command fails or whose promise does not hold is reported; the rest go on
                if args.write:
                    say(f"{page.relative_to(ROOT)}: {'rewritten' if write(page, folder, say) else 'unchanged'}")
                    continue
                problems = check(page, folder, say)
            except (RuntimeError, ValueError) as e:
                problems = [str(e)]
            failed += bool(problems)
            say("\n".join(problems) if problems else f"{page.relative_to(ROOT)}: in sync")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
