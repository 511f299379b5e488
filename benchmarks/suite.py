"""The test suite's time as CI takes it: a clean clone, the README's set-up and test command.

    python benchmarks/suite.py                       # clone this checkout's HEAD, set up, test
    python benchmarks/suite.py --plain-pip           # also time a plain pip install, to compare
    python benchmarks/suite.py --log LOG --setup-s S --tests-s T   # record a run made already

Records the set-up and test wall times, the pytest summary and the 20 slowest test phases,
with the machine, in benchmarks/results/suite.json, and writes them into docs/architecture.md
between the `suite:begin` and `suite:end` markers.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import tempfile
import time
from pathlib import Path

from machine import machine_info, speed_probe  # benchmarks/machine.py, beside this script
from ropedyn.atomic import write_json_atomic

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "suite.json"
PAGE = ROOT / "docs" / "architecture.md"
BEGIN, END = "<!-- suite:begin -->", "<!-- suite:end -->"
DURATION = re.compile(r"^(\d+\.\d+)s (setup|call|teardown)\s+(\S+)$")
TEST_COMMAND = "PYTHONDONTWRITEBYTECODE= .venv/bin/python -m pytest -q"
PLAIN_SETUP = 'python3 -m venv .venv && .venv/bin/pip install -q -e ".[dev]"'
SUMMARY = re.compile(r"^=*\s*(.*(passed|failed).* in [\d.]+s.*?)\s*=*$")


def parse(log: str) -> dict:
    slowest, failed = [], []
    summary = None
    for line in log.splitlines():
        if line.startswith(("FAILED ", "ERROR ")):
            failed.append(line)
        m = DURATION.match(line.strip())
        if m:
            slowest.append({"seconds": float(m[1]), "phase": m[2], "test": m[3]})
        s = SUMMARY.match(line.strip())
        if s:
            summary = s[1]
    slowest = sorted(slowest, key=lambda r: -r["seconds"])[:20]
    return {"summary": summary, "failed": failed, "slowest": slowest}


def readme_command(readme: Path = ROOT / "README.md") -> tuple[str, str]:
    """The README's first command, split into its set-up and its test command (two shell
    lines; the tests `PYTHONDONTWRITEBYTECODE= .venv/bin/python -m pytest -q`): what CI
    (.ci/run) runs, benchmarked as it is."""
    text = readme.read_text()
    block = text.split("```bash\n", 1)[1].split("```", 1)[0]
    joined = block.replace("\\\n", " ")
    line = next(ln for ln in joined.splitlines() if ln.rstrip().endswith(TEST_COMMAND))
    return line.rstrip()[: -len(TEST_COMMAND)].rstrip().removesuffix("&&").strip(), TEST_COMMAND


def _set_up(clone: Path, setup: str) -> float:
    start = time.perf_counter()
    subprocess.run(["bash", "-c", setup], cwd=clone, check=True)
    return time.perf_counter() - start


def clean_run(plain_pip: bool = False) -> tuple[str, float, float, float | None]:
    """Set-up and test seconds of the README's command on a clean clone; with `plain_pip`, also
    the set-up seconds of a plain `pip install -q -e ".[dev]"` (pip compiling as it installs)
    in a second clone, for comparison."""
    setup_cmd, test_cmd = readme_command()
    with tempfile.TemporaryDirectory(prefix="ropedyn-suite-") as tmp:
        plain = None
        if plain_pip:
            other = Path(tmp) / "plain"
            subprocess.run(["git", "clone", "-q", str(ROOT), str(other)], check=True)
            plain = _set_up(other, PLAIN_SETUP)
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        setup = _set_up(clone, setup_cmd)
        start = time.perf_counter()
        test = f"{test_cmd} --durations=20 -p no:cacheprovider"
        done = subprocess.run(["bash", "-c", test], cwd=clone, capture_output=True, text=True)
        return done.stdout + done.stderr, setup, time.perf_counter() - start, plain


def block(result: dict) -> str:
    m = result["machine"]
    lines = [
        BEGIN,
        f"Measured by `python benchmarks/suite.py` ({m.get('cpu', '?')}, "
        f"{m.get('cores_available', '?')} cores, one-minute load "
        f"{m['load_average_at_start'][0]:.2f} when recorded, {m['date'][:10]}): set-up "
        f"{result['setup_s']:.0f} s, tests {result['tests_s']:.0f} s "
        f"({result['summary']})."
        + (
            f" Host speed (`speed_probe`, one thread): 512 x 512 matmul 200 times in "
            f"{result['speed_probe']['matmul_512_x200_s']:.2f} s, a 3M-step Python loop in "
            f"{result['speed_probe']['python_loop_3m_s']:.2f} s."
            if result.get("speed_probe")
            else ""
        )
        + (
            f' The same set-up by a plain `pip install -q -e ".[dev]"`, pip compiling each '
            f"file as it installs: {result['setup_plain_pip_s']:.0f} s."
            if result.get("setup_plain_pip_s")
            else ""
        )
        + " The 20 slowest phases:",
        "",
        "| seconds | phase | test |",
        "|---|---|---|",
    ]
    lines += [f"| {r['seconds']:.1f} | {r['phase']} | `{r['test']}` |" for r in result["slowest"]]
    return "\n".join([*lines, END])


def write_page(result: dict) -> None:
    text = PAGE.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{PAGE} has no {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN, 1)
    PAGE.write_text(head + block(result) + rest.split(END, 1)[1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, help="the output of a run made already")
    parser.add_argument("--setup-s", type=float, help="its set-up seconds")
    parser.add_argument("--tests-s", type=float, help="its test seconds")
    parser.add_argument(
        "--plain-pip",
        action="store_true",
        help='also time a plain pip install -q -e ".[dev]" (pip compiling as it installs)',
    )
    args = parser.parse_args(argv)
    if args.log is not None:
        if args.setup_s is None or args.tests_s is None:
            parser.error("--log needs --setup-s and --tests-s")
        log, setup, tests, plain = args.log.read_text(), args.setup_s, args.tests_s, None
        speed = None
    else:
        speed = speed_probe()  # before the run: the host's speed as the run starts
        log, setup, tests, plain = clean_run(args.plain_pip)
    result = {"setup_s": setup, "tests_s": tests, **parse(log), "machine": machine_info()}
    if speed is not None:
        result["speed_probe"] = {**speed, "after": speed_probe()}
    if plain is not None:
        result["setup_plain_pip_s"] = plain
    if result["summary"] is None:
        raise SystemExit("no pytest summary line in the log")
    write_json_atomic(OUT, result)
    write_page(result)
    print(f"setup {setup:.0f} s, tests {tests:.0f} s: {result['summary']}; wrote {OUT.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
