"""Mutation testing of the plant, the ECU and the bus contract with cosmic-ray: do the tests catch a bug?

    python tests/mutation/run.py [--packages plant ecu dbc] [--sample 60 60 40] [--seed 1] [--out DIR]
    python tests/mutation/run.py --recheck DIR/PACKAGE.json [--out DIR]

For each package, cosmic-ray lists every mutation its operators can make of the package's source (an
operator swapped, a comparison turned, a constant changed, a condition negated …), this script keeps a seeded
random sample of them, and cosmic-ray applies each in turn and runs that package's fast tests (``TESTS``
below): a failing test kills the mutant, a passing suite lets it survive. It works on a copy of the checkout
(``--out``, default ``build/mutation``), imported through a tree of symlinks on ``PYTHONPATH``, so the
checkout and its installed environment are never touched. The plant's kernels are numba-compiled and
cosmic-ray rewrites the file on disk, so each plant mutant is compiled afresh (≈ 15 s); the others take a
few seconds. Operators that can only make a type error of this code (bit operators and ``is`` on floats,
removing ``@jit``/``@dataclass``) are left out: such a mutant dies of a crash, which says nothing of the
tests. Prints the kill rate per package and every survivor with its diff; writes ``DIR/PACKAGE.json``.
``--recheck`` applies each survivor of such a file again to a fresh copy of the checkout as it is now and
says, per mutant, which test kills it (or that it still survives); writes ``DIR/PACKAGE.recheck.json``.
Needs ``pip install -e ".[mutation]"``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: the fast tests that speak for each package (a few seconds with the numba cache warm)
TESTS = {
    "plant": [
        "tests/test_physics.py",
        "tests/test_plant_blocks.py",
        "tests/test_params.py",
        "tests/test_requirements.py",
        "tests/test_sequences.py",
        "tests/test_table3.py::test_every_row_stays_within_half_a_millisecond_of_the_snapshot",
        "tests/test_faults.py",
        "-m",
        "not slow",
    ],
    "ecu": [
        "tests/test_ecu.py",
        "tests/test_tcu.py",
        "tests/test_requirements.py",
        "tests/test_sequences.py",
        "tests/test_faults.py",
        "tests/test_table3.py::test_every_row_stays_within_half_a_millisecond_of_the_snapshot",
        "-m",
        "not slow",
    ],
    "dbc": [
        "tests/test_dbc.py",
        "tests/test_requirements.py",
        "tests/test_faults.py",
        "tests/test_table3.py::test_every_row_stays_within_half_a_millisecond_of_the_snapshot",
        "-m",
        "not slow",
    ],
}
#: modules left out: how the plant is compiled, not what it computes
EXCLUDED = {"plant": ["*/jit.py"], "ecu": [], "dbc": []}
EXCLUDED_OPERATORS = [
    r"core/ReplaceBinaryOperator_.*_(BitOr|BitAnd|BitXor|LShift|RShift)",
    r"core/ReplaceBinaryOperator_(BitOr|BitAnd|BitXor|LShift|RShift)_.*",
    r"core/ReplaceComparisonOperator_.*_(Is|IsNot)$",
    r"core/ReplaceComparisonOperator_(Is|IsNot)_.*",
    r"core/ReplaceUnaryOperator_.*_(Invert|Not)$",
    r"core/RemoveDecorator",
]


def copy_checkout(dest: Path) -> Path:
    """The checkout's files (tracked, and new ones git does not ignore) copied to ``dest/src``."""
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    src = dest / "src"
    if src.exists():
        shutil.rmtree(src)
    for name in files:
        target = src / name
        if (ROOT / name).is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, target)
    return src


def import_tree(src: Path) -> Path:
    """Make the copy importable as installed: its ``dctsim/`` gets symlinks to the card's folders (pyproject's
    package-dir), so ``import dctsim.plant`` finds the copy's ``plant/`` — from the copy's folder, and from
    anywhere with the copy on ``PYTHONPATH``."""
    for folder in ("dbc", "plant", "ecu", "scenarios"):
        link = src / "dctsim" / folder
        if not link.exists():
            link.symlink_to(src / folder, target_is_directory=True)
    return src


def write_config(path: Path, package: str, src: Path, timeout: float) -> None:
    excluded = ", ".join(json.dumps(e) for e in EXCLUDED[package])
    operators = ", ".join(json.dumps(e) for e in EXCLUDED_OPERATORS)
    path.write_text(f"""[cosmic-ray]
module-path = {json.dumps(str(src / package))}
timeout = {timeout}
excluded-modules = [{excluded}]
test-command = "{test_command(package, src)}"

[cosmic-ray.distributor]
name = "local"

[cosmic-ray.filters.operators-filter]
exclude-operators = [{operators}]
""")


def sample(session: Path, keep: int, seed: int) -> int:
    """Keep ``keep`` of the session's pending mutants at random (seeded); mark the others skipped."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session), WorkDB.Mode.open) as db:
        # job ids are random per session: order by what the mutant is, so a seed picks the same mutants
        items = sorted(
            db.pending_work_items,
            key=lambda item: (
                str(item.mutations[0].module_path),
                item.mutations[0].operator_name,
                item.mutations[0].occurrence,
            ),
        )
        pending = [item.job_id for item in items]
        chosen = set(random.Random(seed).sample(pending, min(keep, len(pending))))
        db.set_multiple_results(
            [j for j in pending if j not in chosen], WorkResult(worker_outcome=WorkerOutcome.SKIPPED)
        )
        return len(pending)


def report(session: Path, src: Path) -> dict:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    killed, survived, incompetent = 0, [], 0
    with use_db(str(session), WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            mutation = item.mutations[0]
            where = f"{Path(mutation.module_path).relative_to(src)}:{mutation.start_pos[0]}"
            if result.test_outcome == TestOutcome.SURVIVED:
                survived.append(
                    {
                        "where": where,
                        "module": str(Path(mutation.module_path).relative_to(src)),
                        "operator": mutation.operator_name,
                        "occurrence": mutation.occurrence,
                        "diff": result.diff,
                    }
                )
            elif result.test_outcome == TestOutcome.INCOMPETENT:
                incompetent += 1
            else:
                killed += 1
    # an incompetent mutant stops the tests from running at all (it does not import): it says nothing of them
    judged = killed + len(survived)
    return {
        "mutants": judged + incompetent,
        "killed": killed,
        "incompetent": incompetent,
        "survived": survived,
        "kill_rate": killed / judged if judged else None,
    }


def test_command(package: str, src: Path) -> str:
    """What cosmic-ray runs per mutant, in the copy: this script's ``--judge``."""
    return f"{sys.executable} {src / 'tests' / 'mutation' / 'run.py'} --judge {package}"


def judge(package: str) -> int:
    """The verdict on one mutant of ``package`` (run in the copy): the package's fast tests, then, if they
    pass, the type check CI runs (``.ci/typecheck``); non-zero if either fails, that is the mutant killed."""
    pytest = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *TESTS[package]]
    tests = subprocess.run(pytest, cwd=ROOT)
    if tests.returncode != 0:
        return tests.returncode
    types = subprocess.run(
        ["bash", str(ROOT / ".ci" / "typecheck")], cwd=ROOT, capture_output=True, text=True
    )
    if types.returncode != 0:
        print("FAILED .ci/typecheck (mypy)\n" + types.stdout, flush=True)
    return types.returncode


def recheck(results: Path, out: Path, env: dict, timeout: float) -> int:
    """Apply each survivor of ``results`` to a fresh copy of the checkout; which test kills it now.

    A survivor is re-applied by its diff's text, not by cosmic-ray's occurrence index (which shifts when
    the module gains code): the line it changed must still be in the module exactly once, else the mutant
    is reported GONE (that code changed or moved into a copy; a new run judges it)."""
    package = results.stem
    survivors = json.loads(results.read_text())["survived"]
    src = import_tree(copy_checkout(out / "recheck"))
    env = {**env, "PYTHONPATH": str(src)}
    rows, still, gone = [], 0, 0
    for s in survivors:
        body = [ln for ln in s["diff"].splitlines() if not ln.startswith(("---", "+++"))]
        removed = [ln[1:] for ln in body if ln.startswith("-")]
        added = [ln[1:] for ln in body if ln.startswith("+")]
        path = src / s["module"]
        original = path.read_text()
        lines = original.splitlines(keepends=True)
        at = [i for i, ln in enumerate(lines) if len(removed) == 1 and ln.rstrip("\n") == removed[0]]
        if len(removed) != 1 or len(added) != 1 or len(at) != 1:
            rows.append({**s, "outcome": "gone", "killed_by": []})
            gone += 1
            print(f"  {s['where']} {s['operator']} #{s['occurrence']}: GONE (that code changed)", flush=True)
            continue
        lines[at[0]] = added[0] + "\n"
        path.write_text("".join(lines))
        try:
            proc = subprocess.run(
                [sys.executable, str(src / "tests" / "mutation" / "run.py"), "--judge", package],
                cwd=src,
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
            )
            killed, output = proc.returncode != 0, proc.stdout
        except subprocess.TimeoutExpired:
            killed, output = True, f"timed out after {timeout:g} s"
        finally:
            path.write_text(original)
        failed = [ln.split()[1] for ln in output.splitlines() if ln.startswith("FAILED ")]
        still += not killed
        rows.append({**s, "outcome": "killed" if killed else "survived", "killed_by": failed[:1]})
        verdict = "killed by " + (failed[0] if failed else output.strip()[-80:]) if killed else "SURVIVES"
        print(f"  {s['where']} {s['operator']} #{s['occurrence']}: {verdict}", flush=True)
    (out / f"{package}.recheck.json").write_text(json.dumps(rows, indent=2))
    print(
        f"{package}: of {len(rows)} survivors {len(rows) - still - gone} now killed, {still} survive, "
        f"{gone} gone",
        flush=True,
    )
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--packages", nargs="+", default=["plant", "ecu", "dbc"], choices=sorted(TESTS))
    ap.add_argument("--sample", nargs="+", type=int, default=[60, 60, 40], help="mutants per package")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=240.0, help="s per mutant (a compile included)")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "mutation")
    ap.add_argument("--recheck", type=Path, metavar="PACKAGE.json", help="re-apply the survivors of a run")
    ap.add_argument("--judge", choices=sorted(TESTS), help=argparse.SUPPRESS)  # per mutant, in the copy
    args = ap.parse_args()
    if args.judge:
        return judge(args.judge)
    if shutil.which("cosmic-ray") is None:
        print(
            "tests/mutation/run.py: cosmic-ray is not installed: pip install -e '.[mutation]'",
            file=sys.stderr,
        )
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "DCTSIM_DBC"}
    if args.recheck:
        return recheck(args.recheck, args.out, env, args.timeout)
    src = copy_checkout(args.out)
    tree = import_tree(src)
    env["PYTHONPATH"] = str(tree)
    summary = {}
    samples = args.sample + [args.sample[-1]] * len(args.packages)
    for package, keep in zip(args.packages, samples, strict=False):
        config, session = args.out / f"{package}.toml", args.out / f"{package}.sqlite"
        session.unlink(missing_ok=True)
        write_config(config, package, src, args.timeout)
        subprocess.run(["cosmic-ray", "init", str(config), str(session)], cwd=src, env=env, check=True)
        subprocess.run(["cr-filter-operators", str(session), str(config)], cwd=src, env=env, check=True)
        listed = sample(session, keep, args.seed)
        baseline = subprocess.run(["cosmic-ray", "baseline", str(config)], cwd=src, env=env)
        if baseline.returncode != 0:
            print(f"{package}: the tests fail without any mutation; nothing to measure", file=sys.stderr)
            return 1
        print(f"[mutation] {package}: {keep} of {listed} mutants", file=sys.stderr, flush=True)
        subprocess.run(["cosmic-ray", "exec", str(config), str(session)], cwd=src, env=env, check=True)
        result = report(session, src)
        result["listed"] = listed
        summary[package] = result
        (args.out / f"{package}.json").write_text(json.dumps(result, indent=2))
        rate = result["kill_rate"]
        print(
            f"{package}: {result['mutants']} mutants of {listed}: killed {result['killed']}, survived "
            f"{len(result['survived'])}, incompetent {result['incompetent']} (left out of the rate): "
            f"{'—' if rate is None else f'{100 * rate:.1f} %'} killed",
            flush=True,
        )
        for s in result["survived"]:
            print(f"  survived {s['where']} {s['operator']}\n{s['diff']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
