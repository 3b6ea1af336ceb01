"""Mutation testing of the safety-critical math: runs mutmut per module, prints the scores.

A developer tool (``make mutation``), not part of CI. The modules are ``[tool.mutmut]
only_mutate`` in pyproject.toml; each is tested with its own test file,
``tests/test_<module>.py``, which must be listed in ``pytest_add_cli_args_test_selection``.

mutmut 3 copies drake_safety/ into mutants/, runs the selected tests once to learn which tests
call which function, then runs each mutant against the tests that call the mutated function.
This script runs ``mutmut run 'drake_safety.core.<module>.*'`` per module (its output goes to
mutants/mutmut-run-<module>.log), then reads
``mutmut results --all=true`` and prints

    module | mutants | killed | survived | other | score

with score = killed / mutants (a timeout counts as killed; "other" is mutmut's "no tests",
"suspicious", "segfault", "skipped" and "not checked"). It says when the tests mutmut ran
for a module include some from other selected test files (the safety planner's tests call the
mode machine, for example): those kills count in the module's score.

    python tools/mutation_report.py                 # every module, from a fresh mutants/
    python tools/mutation_report.py --module danger # one module
    python tools/mutation_report.py --survivors     # also list the surviving mutants
    mutmut show NAME                                # the diff of one mutant

Exit status: non-zero if mutmut fails or a score is below ``--fail-under`` (percent,
default 0).
"""

from __future__ import annotations

import argparse
import collections
import json
import pathlib
import shutil
import subprocess
import sys
import time
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "mutants"
KILLED = {"killed", "timeout", "caught by type check"}
SURVIVED = {"survived"}


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]


def _modules(config: dict) -> dict[str, tuple[str, str]]:
    """{short name: (dotted module, test file)} from only_mutate, in its order."""
    selection = set(config.get("pytest_add_cli_args_test_selection", []))
    modules = {}
    for path in config["only_mutate"]:
        p = pathlib.PurePosixPath(path)
        test_file = f"tests/test_{p.stem}.py"
        if test_file not in selection:
            sys.exit(f"{test_file} (the tests of {path}) is not in [tool.mutmut] "
                     "pytest_add_cli_args_test_selection")
        modules[p.stem] = (".".join(p.with_suffix("").parts), test_file)
    return modules


def _mutmut() -> str:
    exe = pathlib.Path(sys.executable).with_name("mutmut")
    found = str(exe) if exe.exists() else shutil.which("mutmut")
    if not found:
        sys.exit("mutmut is not installed: pip install -e '.[mutation]'")
    return found


def _results(mutmut: str) -> dict[str, str]:
    """{mutant name: status} from `mutmut results --all=true` ("    name: status" lines)."""
    out = subprocess.run([mutmut, "results", "--all=true"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    results = {}
    for line in out.splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep:
            results[name] = status
    return results


def _foreign_tests(dotted: str, test_file: str) -> set[str]:
    """Tests mutmut mapped to the module's functions that are not in its test file (from
    mutants/mutmut-stats.json; an unreadable file skips the check)."""
    try:
        stats = json.loads((MUTANTS / "mutmut-stats.json").read_text())
        by_function = stats["tests_by_mangled_function_name"]
    except (OSError, ValueError, KeyError):
        return set()
    return {test for function, tests in by_function.items()
            if function.startswith(dotted + ".") for test in tests
            if not test.startswith(test_file + "::")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--module", action="append", help="only this module (repeatable), "
                        "e.g. danger")
    parser.add_argument("--keep", action="store_true",
                        help="reuse mutants/ (and mutmut's cached test mapping) from a "
                        "previous run instead of starting afresh")
    parser.add_argument("--survivors", action="store_true", help="list the surviving mutants")
    parser.add_argument("--fail-under", type=float, default=0.0, metavar="PERCENT")
    args = parser.parse_args(argv)

    modules = _modules(_config())
    chosen = args.module or list(modules)
    unknown = set(chosen) - set(modules)
    if unknown:
        sys.exit(f"unknown module(s) {sorted(unknown)}; known: {list(modules)}")
    mutmut = _mutmut()
    if not args.keep and MUTANTS.exists():
        shutil.rmtree(MUTANTS)

    for name in chosen:
        dotted, test_file = modules[name]
        print(f"mutmut: {dotted} with {test_file} ...", end=" ", flush=True)
        start = time.monotonic()
        MUTANTS.mkdir(exist_ok=True)
        log = MUTANTS / f"mutmut-run-{name}.log"
        with log.open("w") as out:
            run = subprocess.run([mutmut, "run", f"{dotted}.*"], cwd=ROOT, stdout=out,
                                 stderr=subprocess.STDOUT)
        print(f"{time.monotonic() - start:.0f} s (log: {log.relative_to(ROOT)})", flush=True)
        if run.returncode != 0:
            print(log.read_text()[-4000:], file=sys.stderr)
            print(f"mutmut run failed for {dotted} (exit {run.returncode})", file=sys.stderr)
            return run.returncode

    results = _results(mutmut)
    rows, survivors, problems, notes = [], [], [], []
    for name in chosen:
        dotted, test_file = modules[name]
        statuses = collections.Counter(status for mutant, status in results.items()
                                       if mutant.startswith(dotted + "."))
        total = sum(statuses.values())
        killed = sum(statuses[s] for s in KILLED)
        survived = sum(statuses[s] for s in SURVIVED)
        score = 100.0 * killed / total if total else 0.0
        rows.append((dotted, total, killed, survived, total - killed - survived, score))
        survivors += sorted(m for m, s in results.items()
                            if m.startswith(dotted + ".") and s not in KILLED)
        foreign = _foreign_tests(dotted, test_file)
        if foreign:  # e.g. the safety planner's tests exercise the mode machine too
            notes.append(f"{dotted}: its score also counts {len(foreign)} tests outside "
                         f"{test_file}, e.g. {sorted(foreign)[:2]}")
        if score < args.fail_under:
            problems.append(f"{dotted}: score {score:.1f} % < {args.fail_under} %")

    header = ("module", "mutants", "killed", "survived", "other", "score")
    width = max(len(header[0]), *(len(r[0]) for r in rows))
    print()
    print(f"{header[0]:<{width}} | {header[1]:>7} | {header[2]:>6} | {header[3]:>8} | "
          f"{header[4]:>5} | {header[5]:>7}")
    print(f"{'-' * width}-|-{'-' * 7}-|-{'-' * 6}-|-{'-' * 8}-|-{'-' * 5}-|-{'-' * 7}")
    for dotted, total, killed, survived, other, score in rows:
        print(f"{dotted:<{width}} | {total:>7} | {killed:>6} | {survived:>8} | {other:>5} | "
              f"{score:>6.1f}%")
    if args.survivors and survivors:
        print("\nnot killed (see `mutmut show NAME`):")
        for mutant in survivors:
            print(f"  {mutant}: {results[mutant]}")
    for note in notes:
        print(f"note: {note}")
    for problem in problems:
        print(problem, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
