"""Mutation testing of the numeric core with cosmic-ray, one module at a time (`make mutation`).

Usage::

    python mutation/run.py                 # every module of mutation/modules.toml
    python mutation/run.py exact table     # some modules
    python mutation/run.py --list exact    # print the surviving mutants (diffs) of the last run

Why cosmic-ray, and how a run stays honest:

* cosmic-ray writes each mutant into the source file and runs a fresh ``pytest`` process for
  it, so no cache of a Python process (the ``lru_cache`` of the CasADi Functions built by
  ``controller``, ``hybrid``, ``sampled``) can hold a Function built from the unmutated code.
  The compiled native loop is cached on disk under the digest of its generated C, so a mutant
  that changes the generated code gets its own library. Bytecode is not written
  (``PYTHONDONTWRITEBYTECODE``) and the module's stale ``.pyc`` files are removed first.
* The mutants are written into a copy of the checkout (``build/mutation/tree``, imported
  through ``PYTHONPATH``), never into the working tree, so the checkout stays usable during a run.
* Before mutating, the module's tests run once unmutated (they must pass) and once against a
  copy whose module raises on import (they must fail): a run whose tests do not see the copied
  module stops there instead of reporting false survivors.
* The operators are a mutmut-like set (arithmetic + <-> -, * <-> /, ** -> *, // -> /, % -> /;
  comparisons at their boundary and negated; unary minus dropped; ``not`` added or removed;
  True <-> False; and <-> or; break <-> continue; numbers +-1; loops run zero times; caught
  exception types replaced).  Bit operators, variable insertion/replacement and decorator
  removal are left out.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shlex
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "build" / "mutation"
TREE = WORK / "tree"  # set per module by use_tree(): two modules can run at once in two processes


def use_tree(name: str) -> None:
    global TREE
    TREE = WORK / name / "tree"

OPERATORS = re.compile(
    r"core/("
    r"ReplaceBinaryOperator_(Add_Sub|Sub_Add|Mul_Div|Div_Mul|Pow_Mul|FloorDiv_Div|Mod_Div)"
    r"|ReplaceComparisonOperator_(Lt_LtE|LtE_Lt|Gt_GtE|GtE_Gt|Eq_NotEq|NotEq_Eq|Is_IsNot|IsNot_Is|In_NotIn|NotIn_In)"
    r"|ReplaceUnaryOperator_(USub_UAdd|Delete_Not)"
    r"|AddNot|ReplaceTrueWithFalse|ReplaceFalseWithTrue|ReplaceAndWithOr|ReplaceOrWithAnd"
    r"|ReplaceBreakWithContinue|ReplaceContinueWithBreak|NumberReplacer|ZeroIterationForLoop|ExceptionReplacer"
    r")$"
)


def load_modules() -> dict:
    with open(ROOT / "mutation" / "modules.toml", "rb") as f:
        return tomllib.load(f)


def copy_tree() -> None:
    """The checkout's files (tracked and untracked, not ignored) into TREE, with the package's
    mapped folders laid out as in a wheel (fmu/ -> billiard_unfolding/fmu/sources, paper_repro/)."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    if TREE.exists():
        shutil.rmtree(TREE)
    for rel in filter(None, files):
        src = ROOT / rel
        if not src.is_file():
            continue
        dst = TREE / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
    pkg = TREE / "toolkit" / "billiard_unfolding"
    shutil.copytree(TREE / "fmu", pkg / "fmu" / "sources", dirs_exist_ok=True)
    shutil.copytree(TREE / "paper_repro", pkg / "paper_repro", dirs_exist_ok=True)


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(TREE / "toolkit") + os.pathsep + e.get("PYTHONPATH", "")
    e["PYTHONDONTWRITEBYTECODE"] = "1"
    e.setdefault("BILLIARD_FMU_DIR", str(WORK / "fmu"))
    return e


#: Hypothesis runs with a fixed seed and without its example database: an example saved while
#: one mutant was tested would otherwise be replayed on the next ones (and an example that fails
#: on the unmutated code, found by chance during a run, would kill every later mutant)
HYPOTHESIS_SEED = 20261215


def paths(spec: dict) -> list[str]:
    """The files of a module entry: ``path`` is a file, a package's folder or a list of them, mutated together."""
    out = []
    for p in [spec["path"]] if isinstance(spec["path"], str) else list(spec["path"]):
        full = TREE / p
        out += [str(f.relative_to(TREE)) for f in sorted(full.rglob("*.py"))] if full.is_dir() else [p]
    return out


def test_command(spec: dict) -> list[str]:
    tests = [t for t in spec["tests"] if (TREE / t).exists()]
    pytest = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
              f"--hypothesis-seed={HYPOTHESIS_SEED}", *tests, *paths(spec)]
    return ["sh", "-c", "rm -rf .hypothesis && exec " + shlex.join(pytest)]


def run_tests(cmd: list[str], timeout: float | None = None) -> tuple[int, float, str]:
    t0 = time.monotonic()
    p = subprocess.run(cmd, cwd=TREE, env=env(), capture_output=True, text=True, timeout=timeout)
    return p.returncode, time.monotonic() - t0, p.stdout[-3000:] + p.stderr[-3000:]


def sanity(name: str, spec: dict) -> float:
    """The tests pass on the copy and fail when each copied file is broken; returns the baseline time."""
    cmd = test_command(spec)
    rc, dt, out = run_tests(cmd)
    if rc != 0:
        sys.exit(f"{name}: the tests fail on the unmutated code:\n{out}")
    for path in paths(spec):
        target = TREE / path
        original = target.read_text()
        target.write_text('raise RuntimeError("mutation sanity check: the copied module is imported")\n' + original)
        try:
            rc_broken, _, out = run_tests(cmd)
        finally:
            target.write_text(original)
        if rc_broken == 0:
            sys.exit(f"{name}: the tests pass with the copied module broken: they do not import {target}")
    return dt


def stable_hash(*parts) -> int:
    return int(hashlib.sha256("|".join(map(str, parts)).encode()).hexdigest()[:12], 16)


def source_line(spec: dict, mutation) -> str:
    lines = (TREE / mutation.module_path).read_text().splitlines()
    return lines[mutation.start_pos[0] - 1].strip()


def write_config(name: str, spec: dict, timeout: float) -> Path:
    d = WORK / name
    d.mkdir(parents=True, exist_ok=True)
    config = d / "config.toml"
    config.write_text(
        "[cosmic-ray]\n"
        f"module-path = {json.dumps(paths(spec))}\n"
        f"timeout = {timeout:.0f}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(shlex.join(test_command(spec)))}\n"
        '\n[cosmic-ray.distributor]\nname = "local"\n'
    )
    return config


def prepare(name: str, spec: dict, timeout: float) -> Path:
    """cosmic-ray session for one module: init, then skip the operators left out and the sampled-out mutants."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    config = write_config(name, spec, timeout)
    db = WORK / name / "session.sqlite"
    db.unlink(missing_ok=True)
    subprocess.run([str(Path(sys.executable).with_name("cosmic-ray")), "init", str(config), str(db)], cwd=TREE,
                   env=env(), check=True)
    step = int(spec.get("sample", 1))
    with use_db(str(db), WorkDB.Mode.open) as work_db:
        for item in work_db.pending_work_items:
            m = item.mutations[0]
            if not OPERATORS.match(m.operator_name):
                reason = "operator left out"
            elif step > 1 and stable_hash(m.operator_name, m.occurrence, source_line(spec, m)) % step:
                reason = "sampled out"
            else:
                continue
            work_db.set_result(item.job_id, WorkResult(output=reason, worker_outcome=WorkerOutcome.SKIPPED))
    return config


def mutated_line(diff: str | None) -> str:
    """The line a mutant writes (stripped), from cosmic-ray's diff."""
    added = [ln[1:].strip() for ln in (diff or "").splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    return added[0] if added else ""


def module_file(spec: dict, mutation) -> str:
    """The file of a mutant, relative to the module's folder (``""`` for a one-file module)."""
    file = Path(mutation.module_path)
    roots = [Path(p) for p in ([spec["path"]] if isinstance(spec["path"], str) else spec["path"])]
    for root in roots:
        if file == root:
            return "" if len(roots) == 1 else root.name
        if file.is_relative_to(root):
            return file.relative_to(root).as_posix()
    return file.as_posix()


def equivalent_reason(spec: dict, mutation, diff: str | None) -> str | None:
    """The reason given in modules.toml if this mutant (operator and mutated line, and where given
    the line number and the file in the module's folder) is listed as equivalent."""
    line = mutated_line(diff)
    for e in spec.get("equivalent", []):
        if e["operator"] == mutation.operator_name and e["mutant"] == line and \
                e.get("line", mutation.start_pos[0]) == mutation.start_pos[0] and \
                e.get("file", module_file(spec, mutation)) == module_file(spec, mutation):
            return e["reason"]
    return None


def report(name: str, spec: dict, verbose: bool = False) -> dict:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    counts = dict.fromkeys(("killed", "survived", "equivalent", "timeout", "incompetent", "total", "sampled_out"), 0)
    survivors = []
    with use_db(str(WORK / name / "session.sqlite"), WorkDB.Mode.open) as work_db:
        for item, result in work_db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                if result.output == "sampled out":
                    counts["sampled_out"] += 1
                continue
            counts["total"] += 1
            m = item.mutations[0]
            if result.worker_outcome != WorkerOutcome.NORMAL or result.test_outcome == TestOutcome.INCOMPETENT:
                counts["incompetent"] += 1
            elif result.test_outcome == TestOutcome.KILLED:
                counts["timeout" if result.output == "timeout" else "killed"] += 1
            elif equivalent_reason(spec, m, result.diff):
                counts["equivalent"] += 1
            else:
                counts["survived"] += 1
                where = module_file(spec, m)
                survivors.append((where, m.start_pos[0], m.operator_name, m.occurrence, result.diff))
    survivors.sort()
    (WORK / name / "survivors.txt").write_text(
        "".join(f"{f} line {ln} {op} #{occ}\n{diff}\n".lstrip() for f, ln, op, occ, diff in survivors))
    if verbose:
        for f, ln, op, occ, diff in survivors:
            print(f"--- {name}: {f + ' ' if f else ''}line {ln} {op} #{occ}\n{diff}")
    return counts


def print_table(rows: dict[str, dict], seconds: dict[str, float]) -> None:
    head = f"{'module':<11} {'killed':>6} {'survived':>8} {'equiv.':>6} {'timeout':>7} {'incomp.':>7} {'total':>6}" \
           f" {'score':>7} {'sampled':>9} {'time':>7}"
    print(head)
    print("-" * len(head))
    for name, c in rows.items():
        decided = c["total"] - c["equivalent"] - c["incompetent"]
        score = (c["killed"] + c["timeout"]) / decided if decided else float("nan")
        sampled = f"1/{c['step']}" if c.get("step", 1) > 1 else "all"
        print(f"{name:<11} {c['killed']:>6} {c['survived']:>8} {c['equivalent']:>6} {c['timeout']:>7} "
              f"{c['incompetent']:>7} {c['total']:>6} {score:>7.1%} {sampled:>9} {seconds.get(name, 0):>6.0f}s")
    print("score = (killed + timeout) / (total - equivalent - incompetent); survivors: build/mutation/<module>/"
          "survivors.txt")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help="modules of mutation/modules.toml (default: all)")
    ap.add_argument("--list", action="store_true", help="print the survivors of the last run, do not run")
    ap.add_argument("--survivors", action="store_true",
                    help="re-test only the survivors of the last run (with the tests as they are now)")
    ap.add_argument("--redo-hypothesis", action="store_true",
                    help="with --survivors: also re-test the mutants a Hypothesis example killed")
    args = ap.parse_args(argv)
    modules = load_modules()
    names = args.modules or list(modules)
    unknown = [n for n in names if n not in modules]
    if unknown:
        ap.error(f"unknown module(s) {unknown}; valid: {', '.join(modules)}")
    try:
        import cosmic_ray  # noqa: F401
    except ModuleNotFoundError:
        ap.exit(2, f"{ap.prog}: cosmic-ray is not installed in this environment ({sys.executable}); "
                   "`make mutation` installs it (pip install -e '.[mutation]')\n")
    rows, seconds = {}, {}
    if args.list:
        missing = [n for n in names if not (WORK / n / "session.sqlite").is_file()]
        if missing:
            ap.exit(2, f"{ap.prog}: no run to list for {', '.join(missing)} (no {WORK.relative_to(ROOT)}/<module>/"
                       "session.sqlite); run `make mutation MODULE=<module>` first\n")
        for n in names:
            use_tree(n)
            rows[n] = report(n, modules[n], verbose=True) | {"step": int(modules[n].get("sample", 1))}
        print_table(rows, seconds)
        return 0
    for n in names:
        spec = modules[n]
        t0 = time.monotonic()
        use_tree(n)
        copy_tree()
        for path in paths(spec):
            for pyc in (TREE / path).parent.glob(f"__pycache__/{Path(path).stem}.*.pyc"):
                pyc.unlink()
        baseline = sanity(n, spec)
        db = WORK / n / "session.sqlite"
        if args.survivors and db.exists():
            config = write_config(n, spec, timeout=max(30.0, 5 * baseline))
            with sqlite3.connect(db) as con:
                con.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'")
                if args.redo_hypothesis:  # kills by a Hypothesis example of an earlier, unseeded run
                    con.execute("DELETE FROM work_results WHERE output LIKE '%Failing test case%'")
        else:
            config = prepare(n, spec, timeout=max(30.0, 5 * baseline))
        subprocess.run([str(Path(sys.executable).with_name("cosmic-ray")), "exec", str(config),
                        str(WORK / n / "session.sqlite")], cwd=TREE, env=env(), check=True)
        seconds[n] = time.monotonic() - t0
        rows[n] = report(n, spec) | {"step": int(spec.get("sample", 1))}
        print_table({n: rows[n]}, seconds)
    if len(rows) > 1:
        print()
        print_table(rows, seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
