"""Mutation run of the GCMPC library's guarantee code (issue #11 item 6; not part of CI).

    python -m testbench.perf.mutation               # named mutants + cosmic-ray on margins.py
    python -m testbench.perf.mutation --named-only  # the three named mutants only (~1 min)
    python -m testbench.perf.mutation --skip-named --module gcmpc_fmu/gcmpc/riccati.py \
        --module gcmpc_fmu/gcmpc/condensed.py    # cosmic-ray on several modules, one by one
    python -m testbench.perf.mutation --skip-named --module gcmpc_fmu/gcmpc/margins.py \
        --function _per_channel --lines 186-190  # the per-channel tube's mutants only

Needs the optional extra ``mutation`` (``pip install -e .[mutation]``: cosmic-ray).

Everything runs on a copy of the package and the tests in a temporary directory (the work tree is
never mutated). Two parts:

1. **Named mutants**, the three of the issue, applied as exact source edits (the run stops with
   an error if the source they edit has changed, so they cannot silently become no-ops):
   "no margins" (every tightening coefficient zero), "no error growth" (Cphi = I: the bound
   ||w_k|| <= phi_k + sum rho ||w_j|| replaced by ||w_k|| <= phi_k), "no theta < 1 cost
   correction" (cost_coef = 0). Each must make the guarantee tests fail ("killed").
2. **cosmic-ray** (its operators less the trivially killed ones, ``EXCLUDED``) on each
   ``--module`` (default ``gcmpc_fmu/gcmpc/margins.py``), one worker, each mutant with a
   timeout (``--timeout``), run against that module's FOCUSED test selection
   (``MODULE_TESTS``: the tests that exercise the module's property, fast ones first, with
   ``pytest -x``: a mutant is killed at its first failing test; ``--tests`` overrides it);
   the report gives per module the number of mutants, the killed / survived / incompetent
   counts and the score = killed / (killed + survived), and lists the survivors with their
   source line (``--survivors FILE`` writes them as text, with each mutant's diff).
   ``--function NAME`` / ``--lines A-B`` (repeatable, a union) restrict the run to the mutants
   whose first line is in those functions / line ranges: the others are marked skipped
   ("outside the selected lines", like the mutants a ``--sample`` leaves out), counted apart
   in the report and left out of the score; a function with its own selection
   (``FUNCTION_TESTS``) runs against that one instead of the module's.

The named mutants' test command is the guarantee tests (``TESTS``):
``tests/test_guarantee_bounds.py`` and ``tests/test_gcmpc_guarantees.py``. The focused
selections exist because the whole guarantee suite takes ~3 min per surviving mutant on the
shared 2-core machine; a selection of ~10-20 s makes a module's run ~30-60 min.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TESTS = ("tests/test_guarantee_bounds.py", "tests/test_gcmpc_guarantees.py")
MARGINS = "gcmpc_fmu/gcmpc/margins.py"
NAMED = {
    "no margins": (MARGINS, '    coef = np.einsum("kij,jl->kil", Gam, Cphi)\n',
                   '    coef = 0.0 * np.einsum("kij,jl->kil", Gam, Cphi)\n'),
    "no error growth (Cphi = I)": (MARGINS, "    Cphi = np.linalg.inv(np.eye(N) - rho)\n",
                                   "    Cphi = np.eye(N)\n"),
    "no theta < 1 cost correction": (MARGINS, "cost_coef=cc @ Cphi", "cost_coef=0.0 * cc"),
}

_GB = "tests/test_guarantee_bounds.py::"
_GG = "tests/test_gcmpc_guarantees.py::"
_API = "tests/test_gcmpc_api.py::"
_ADD = "tests/test_additive_channel.py::"
_MUT = "tests/test_gcmpc_exact_bounds.py"
# the exact-bound tests that SOLVE (the online problem: condensed rows, formulation); the rest of
# the file checks design-time quantities only (theta grid, eps, margin_data) and takes ~50 s
_MUT_SOLVE = tuple(_MUT + "::" + t for t in (
    "test_scalar_system_with_an_additive_channel_gets_its_constant",
    "test_margins_against_the_enumerated_worst_case",
    "test_error_growth_and_cost_correction_are_attained_at_step_1",
    "test_uncertainty_through_state_or_input_alone_gets_margins",
    "test_a_margin_record_without_the_additive_constant_is_the_zero_constant",
    "test_step_1_gains_are_exact_for_full_blocks"))
# the rate-aware set's and affine_rows' tests (rate_augmented, affine_rows, rate_extra_rows:
# without them every mutant of those functions survived); the rate-limited closed loop of the
# file is left out (minutes per run)
_RATE = tuple("tests/test_terminal_rate.py::" + t for t in (
    "test_rate_rows_are_the_true_trajectory_rows",
    "test_affine_rows_u_terms_equal_the_simulatederror_impulses",
    "test_rate_aware_errors_by_name",
    "test_rate_aware_set_check_holds_and_fails_when_perturbed"))
# the per-channel ("box") tube's tests (margin_data(channels="box"), _per_channel; ~5 s with
# pytest's start): the random systems against their vertex worst case and the block, the
# slalom's box designs, then the equalities (exact at k = 1, decoupled channels = the scalar
# subsystems' margins, the ball's rotation, channels by value)
_BOXT = ("tests/test_tube_channels.py", "tests/test_tube_channels_exact.py")
MODULE_TESTS: dict[str, tuple[str, ...]] = {
    MARGINS: (
        *_BOXT,
        _MUT, _API + "test_margin_is_tight_upper_bound_on_two_state_case",
        _GG + "test_cost_bound_is_reasonably_tight_for_the_nominal_system",
        _ADD + "test_constant_tightening_is_the_exact_worst_case_without_multiplicative_part[0]",
        _ADD + "test_margins_with_both_channels_bound_an_aligned_adversary[3]",
        _GG + "test_open_loop_policy_constraints_and_cost_bound[0.3-1-3-1]",
        _GB + "test_cost_bound_against_a_cost_maximizing_adversary[104-2-1-1-0.3-6-0.3]",
        _GB + "test_margins_bound_the_multi_step_worst_case[104-2-1-1-0.3-6]",
        # the given error gain (the Kt branch): its shape check and the theta equivalence
        "tests/test_tube_error_gain.py::test_a_given_theta_gain_is_the_theta_margins",
        # the cost bound attained in closed form (kills any undersized correction)
        "tests/test_cost_bound_attained.py",
    ),
    "gcmpc_fmu/gcmpc/riccati.py": (
        _MUT, _GG + "test_cost_bound_is_reasonably_tight_for_the_nominal_system",
        _API + "test_lmi_design_matches_riccati_fixed_point_and_rejects_uncontrollable",
        _API + "test_vehicle_shaped_system",
        _GG + "test_closed_loop_constraints_and_one_step_bound[daqp-1-3-1]",
        _GB + "test_cost_bound_against_a_cost_maximizing_adversary[104-2-1-1-0.3-6-auto]",
    ),
    "gcmpc_fmu/gcmpc/condensed.py": (
        "tests/test_gcmpc_condensed.py",
        _ADD + "test_online_rows_subtract_the_constant_on_a_scalar_system",
        "tests/test_gcmpc_online.py::test_extra_rows_are_enforced_with_their_margins",
        *_MUT_SOLVE, "tests/test_gcmpc_defects.py", _API + "test_paths_agree_with_cvxpy[0-2-1]",
        _GG + "test_open_loop_policy_constraints_and_cost_bound[auto-2-4-2]",
        _GB + "test_margins_bound_the_multi_step_worst_case[104-2-1-1-0.3-6]",
    ),
    "gcmpc_fmu/gcmpc/formulation.py": (
        "tests/test_gcmpc_formulation.py", *_MUT_SOLVE, "tests/test_gcmpc_online.py",
        "tests/test_gcmpc_defects.py",
        _API + "test_paths_agree_with_cvxpy[0-2-1]",
        _API + "test_rate_bound_holds_on_random_systems[0-2-1]",
        _API + "test_paths_agree_with_cvxpy_with_rate_bound_active[0-2-1]",
        _API + "test_planning_rate_rows_bound_the_nominal_plan",
        _ADD + "test_online_rows_subtract_the_constant_on_a_scalar_system",
    ),
    "gcmpc_fmu/gcmpc/terminal.py": (
        "tests/test_gcmpc_terminal_rows.py", "tests/test_terminal_set.py",
        "tests/test_terminal_feasibility.py", *_RATE,
    ),
}

# a function's own selection, used when a run is restricted (--function) to functions that all
# have one: the per-channel tube's mutants are reached only by the box tests, so the module's
# whole selection would run (minutes) for every one of them that survives
FUNCTION_TESTS: dict[tuple[str, str], tuple[str, ...]] = {
    (MARGINS, "_per_channel"): _BOXT,
}

# Operators left out: binary operators replaced by bitwise / shift / modulo / floor division /
# power (on float arrays they raise TypeError or give nonsense at import: trivially killed, and
# they would triple the run time), so the score is over the arithmetic, comparison, constant,
# boolean and loop mutants.
EXCLUDED = [r"core/ReplaceBinaryOperator_\w+_(BitOr|BitAnd|BitXor|LShift|RShift|Mod|FloorDiv|Pow)",
            r"core/ReplaceBinaryOperator_(BitOr|BitAnd|BitXor|LShift|RShift|Mod|FloorDiv|Pow)_\w+"]


def _copy_tree(dst: Path) -> None:
    for name in ("gcmpc_fmu", "tests"):
        shutil.copytree(ROOT / name, dst / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _pytest_cmd(tests: tuple[str, ...] = TESTS) -> list[str]:
    return [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]


def run_named(work: Path) -> list[tuple[str, bool, str, float]]:
    """Apply each named mutant to a fresh copy, run the tests; (name, killed, summary, s)."""
    out = []
    for name, (rel, old, new) in NAMED.items():
        tree = work / ("named-" + name.split()[1])
        _copy_tree(tree)
        path = tree / rel
        src = path.read_text()
        if src.count(old) != 1:
            raise SystemExit(f"named mutant {name!r}: its source line is not (uniquely) in {rel}; "
                             "update the mutant to the current code")
        path.write_text(src.replace(old, new))
        t0 = time.perf_counter()
        res = subprocess.run(_pytest_cmd(), cwd=tree, env=_env(tree), capture_output=True,
                             text=True)
        dt = time.perf_counter() - t0
        last = (res.stdout.strip().splitlines() or [""])[-1]
        out.append((name, res.returncode != 0, last, dt))
        print(f"  {name:32s} {'KILLED' if res.returncode else 'SURVIVED'}  ({dt:.0f} s) {last}",
              flush=True)
    return out


def _outcomes(session: Path) -> Counter:
    """test outcome -> count of a session's run (filtered-out mutants left out)."""
    con = sqlite3.connect(session)
    out = Counter(str(c or "").lower() for c, w in con.execute(
        "SELECT test_outcome, worker_outcome FROM work_results").fetchall()
        if str(w or "").lower() != "skipped")
    con.close()
    return out


SAMPLED_OUT = "sampled out"  # the output text of the mutants a --sample run leaves out


def _sample(session: Path, size: int, seed: int) -> int:
    """Keep ``size`` of the session's pending mutants, drawn with
    ``numpy.random.default_rng(seed)``; mark the others skipped ("sampled out"). The count
    of pending mutants before the draw."""
    import numpy as np
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session), WorkDB.Mode.open) as db:
        pending = sorted(item.job_id for item in db.pending_work_items)
        if size < len(pending):
            keep = set(np.random.default_rng(seed).choice(pending, size, replace=False))
            for job in pending:
                if job not in keep:
                    db.set_result(job, WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                                  output=SAMPLED_OUT))
    return len(pending)


OUTSIDE = "outside the selected lines"  # the output text of the mutants --function/--lines drop


def function_lines(source: str, name: str) -> tuple[int, int]:
    """The (first, last) line, 1-based and inclusive, of the one function ``name`` defines in
    ``source`` (its decorators included; ``Class.name`` for a method); SystemExit when there
    is none or more than one."""
    import ast

    *outer, leaf = name.split(".")
    hits = []
    for node in ast.walk(ast.parse(source)):
        scope = node.body if isinstance(node, ast.ClassDef) and outer == [node.name] else (
            node.body if isinstance(node, ast.Module) and not outer else [])
        for f in scope:
            if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) and f.name == leaf:
                first = min([f.lineno, *(d.lineno for d in f.decorator_list)])
                hits.append((first, f.end_lineno or f.lineno))
    if len(hits) != 1:
        raise SystemExit(f"--function {name}: {len(hits)} definitions of it at module level "
                         "(or in the class), expected one")
    return hits[0]


def parse_lines(text: str) -> tuple[int, int]:
    """``A-B`` (or ``A``) as the inclusive 1-based line range (A, B)."""
    a, _, b = text.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        raise SystemExit(f"--lines {text!r}: expected A-B (1-based, inclusive)") from None
    if not 0 < lo <= hi:
        raise SystemExit(f"--lines {text!r}: expected 0 < A <= B")
    return lo, hi


def _restrict(session: Path, ranges: list[tuple[int, int]]) -> tuple[int, int]:
    """Mark skipped ("outside the selected lines") every pending mutant of the session whose
    first line is in none of ``ranges``; (kept, pending before)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    con = sqlite3.connect(session)
    row_of = dict(con.execute("SELECT job_id, start_pos_row FROM mutation_specs").fetchall())
    con.close()
    with use_db(str(session), WorkDB.Mode.open) as db:
        pending = sorted(item.job_id for item in db.pending_work_items)
        kept = 0
        for job in pending:
            if any(lo <= row_of[job] <= hi for lo, hi in ranges):
                kept += 1
            else:
                db.set_result(job, WorkResult(worker_outcome=WorkerOutcome.SKIPPED,
                                              output=OUTSIDE))
    return kept, len(pending)


def selection_ranges(source: str, functions: list[str], lines: list[str]
                     ) -> list[tuple[int, int, str]]:
    """The line ranges (first, last, what) of ``--function`` and ``--lines`` in ``source``."""
    out = [(*function_lines(source, f), f) for f in functions]
    out += [(*parse_lines(t), "lines") for t in lines]
    return out


def default_tests(module: str, functions: list[str] | None = None) -> tuple[str, ...]:
    """The focused selection of a run: the union of the functions' own selections
    (``FUNCTION_TESTS``) when every function of ``functions`` has one, else the module's
    (``MODULE_TESTS``, else ``TESTS``)."""
    if functions and all((module, f) in FUNCTION_TESTS for f in functions):
        return tuple(dict.fromkeys(t for f in functions for t in FUNCTION_TESTS[module, f]))
    return MODULE_TESTS.get(module, TESTS)


def run_cosmic_ray(work: Path, module: str, timeout: float,
                   tests: tuple[str, ...] | None = None, sessions: Path | None = None,
                   rerun_survivors: bool = False, sample: int | None = None,
                   seed: int = 0, functions: list[str] | None = None,
                   lines: list[str] | None = None) -> dict[str, object]:
    """cosmic-ray init + baseline + exec on ``module`` in a copy, against ``tests`` (default:
    the module's focused selection ``MODULE_TESTS``, else ``TESTS``); the counts of the
    session, the survivors with their source line and diff.

    ``sessions``: a folder where each module's finished session is kept
    (``<stem>.sqlite`` with the module's source as ``<stem>.py.orig``). ``rerun_survivors``:
    start from the kept session instead and re-run only its survivors (tests were added, none
    removed: a killed mutant stays killed), refused when the module's source has changed
    since (cosmic-ray's mutation positions would not match). ``sample``: run only that many
    of the module's mutants, a uniform random draw with ``seed`` (the score is then an
    estimate over the sample; the report says so). ``functions`` / ``lines``: run only the
    mutants whose first line is in one of those functions / ``A-B`` line ranges (the others
    marked skipped, "outside the selected lines"; drawn before ``sample``, which then draws
    among the kept ones)."""
    tree = work / ("cosmic-ray-" + Path(module).stem)
    _copy_tree(tree)
    source = (tree / module).read_text()  # what the session mutates (the work tree may move on)
    bindir = Path(sys.executable).parent
    cr = str(bindir / "cosmic-ray")
    ranges = selection_ranges(source, functions or [], lines or [])
    if tests is None:
        # a selection's files that do not exist (yet) are left out: the "before" run of a
        # module whose new tests are not written
        tests = tuple(t for t in default_tests(module, functions)
                      if (ROOT / t.split("::")[0]).exists())
    cmd = " ".join(shlex.quote(a) for a in _pytest_cmd(tests)[1:])
    cfg = tree / "cosmic-ray.toml"
    cfg.write_text(
        "[cosmic-ray]\n"
        f'module-path = "{module}"\n'
        f"timeout = {timeout}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(Path(sys.executable).as_posix() + ' ' + cmd)}\n\n"
        "[cosmic-ray.distributor]\n"
        'name = "local"\n\n'
        "[cosmic-ray.filters.operators-filter]\n"
        f"exclude-operators = {json.dumps(EXCLUDED)}\n")
    session = tree / "session.sqlite"
    env = _env(tree)
    stem = Path(module).stem
    before: Counter | None = None
    if rerun_survivors:
        if sessions is None or not (sessions / f"{stem}.sqlite").exists():
            raise SystemExit(f"--rerun-survivors: no kept session {stem}.sqlite in {sessions}")
        if (sessions / f"{stem}.py.orig").read_text() != (ROOT / module).read_text():
            raise SystemExit(f"--rerun-survivors: {module} changed since its kept session")
        shutil.copy(sessions / f"{stem}.sqlite", session)
        before = _outcomes(session)
        con = sqlite3.connect(session)
        con.execute("DELETE FROM work_results WHERE lower(test_outcome) = 'survived'")
        con.commit()
        con.close()
        if ranges:  # the kept session's other outcomes stay as they were run
            kept, total = _restrict(session, [(lo, hi) for lo, hi, _ in ranges])
            print(f"  re-run restricted to {kept} of {total} survivors: lines "
                  + ", ".join(f"{lo}-{hi} ({what})" for lo, hi, what in ranges), flush=True)
    else:
        subprocess.run([cr, "init", str(cfg), str(session)], cwd=tree, env=env, check=True)
        subprocess.run([str(bindir / "cr-filter-operators"), str(session), str(cfg)],
                       cwd=tree, env=env, check=True)
        if ranges:
            kept, total = _restrict(session, [(lo, hi) for lo, hi, _ in ranges])
            print(f"  restricted to {kept} of {total} mutants: lines "
                  + ", ".join(f"{lo}-{hi} ({what})" for lo, hi, what in ranges), flush=True)
        if sample is not None:
            print(f"  sample: {sample} of {_sample(session, sample, seed)} mutants "
                  f"(seed {seed})", flush=True)
    base = subprocess.run([cr, "baseline", str(cfg)], cwd=tree, env=env, capture_output=True,
                          text=True)
    if base.returncode != 0:
        raise SystemExit(f"cosmic-ray baseline failed (the unmutated tests fail):\n{base.stdout}"
                         f"\n{base.stderr}")
    t0 = time.perf_counter()
    subprocess.run([cr, "exec", str(cfg), str(session)], cwd=tree, env=env, check=True)
    dt = time.perf_counter() - t0
    if sessions is not None and not rerun_survivors:
        sessions.mkdir(parents=True, exist_ok=True)
        shutil.copy(session, sessions / f"{stem}.sqlite")
        (sessions / f"{stem}.py.orig").write_text(source)
    con = sqlite3.connect(session)
    rows = [(a, b, str(c or "").lower(), str(d or ""), str(e or ""), str(f or ""))
            for a, b, c, d, e, f in con.execute(
                "SELECT m.operator_name, m.start_pos_row, r.test_outcome, r.worker_outcome, "
                "r.diff, r.output "
                "FROM mutation_specs m JOIN work_results r ON m.job_id = r.job_id").fetchall()]
    sampled_out = sum(1 for r in rows if r[3].lower() == "skipped" and r[5] == SAMPLED_OUT)
    outside = sum(1 for r in rows if r[3].lower() == "skipped" and r[5] == OUTSIDE)
    skipped = [r for r in rows if r[3].lower() == "skipped"
               and r[5] not in (SAMPLED_OUT, OUTSIDE)]
    rows = [r for r in rows if r[3].lower() != "skipped"]
    con.close()
    killed = sum(1 for r in rows if r[2] == "killed")
    survived = sorted((r for r in rows if r[2] == "survived"), key=lambda r: (r[1], r[0]))
    src = source.splitlines()
    incompetent = sum(1 for r in rows if r[2] == "incompetent")
    report = subprocess.run([str(bindir / "cr-report"), str(session)], cwd=tree, env=env,
                            capture_output=True, text=True).stdout
    return {"module": module, "mutants": len(rows), "filtered": len(skipped),
            "sampled_out": sampled_out, "outside": outside,
            "ranges": [f"{lo}-{hi} ({what})" for lo, hi, what in ranges], "killed": killed,
            "survived": len(survived), "incompetent": incompetent,
            "score": killed / max(killed + len(survived), 1), "seconds": dt,
            "tests": tests, "before": dict(before) if before is not None else None,
            "survivors": [(r[0], r[1], src[r[1] - 1].strip() if 0 < r[1] <= len(src) else "",
                           r[4]) for r in survived], "report_tail":
            "\n".join(report.strip().splitlines()[-4:])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--module", action="append", default=None,
                    help=f"module for cosmic-ray (path; repeatable; default {MARGINS})")
    ap.add_argument("--named-only", action="store_true", help="skip the cosmic-ray part")
    ap.add_argument("--skip-named", action="store_true", help="skip the named mutants")
    ap.add_argument("--tests", nargs="+", default=None,
                    help="test selection for cosmic-ray (default: the module's MODULE_TESTS)")
    ap.add_argument("--timeout", type=float, default=120.0, help="s per mutant (cosmic-ray)")
    ap.add_argument("--survivors", type=Path, default=None,
                    help="write the survivors (line, source, diff) to this text file")
    ap.add_argument("--sessions", type=Path, default=None,
                    help="keep each module's session in this folder (for --rerun-survivors)")
    ap.add_argument("--rerun-survivors", action="store_true",
                    help="re-run only the survivors of the kept sessions (--sessions)")
    ap.add_argument("--exclude-tests", nargs="+", default=(),
                    help="test files left out of the selections (e.g. the 'before' run of "
                         "tests added since)")
    ap.add_argument("--sample", type=int, default=None,
                    help="run a random sample of this many mutants per module (an estimate)")
    ap.add_argument("--seed", type=int, default=0, help="seed of --sample")
    ap.add_argument("--function", action="append", default=None,
                    help="run only the mutants in this function of the module (repeatable; "
                         "Class.method for a method); with FUNCTION_TESTS its own selection")
    ap.add_argument("--lines", action="append", default=None, metavar="A-B",
                    help="run only the mutants whose first line is in A-B (repeatable; with "
                         "--function: the union)")
    args = ap.parse_args(argv)
    modules = args.module or [MARGINS]
    named: list[tuple[str, bool, str, float]] = []
    out_lines: list[str] = []
    with tempfile.TemporaryDirectory(prefix="gcmpc-mutation-") as tmp:
        work = Path(tmp)
        if not args.skip_named:
            print(f"named mutants (tests: {' '.join(TESTS)})")
            named = run_named(work)
        if not args.named_only:
            if shutil.which("cosmic-ray", path=str(Path(sys.executable).parent)) is None:
                raise SystemExit("cosmic-ray is not installed: pip install -e .[mutation]")
            for module in modules:
                tests = tuple(args.tests) if args.tests else None
                if args.exclude_tests:
                    tests = tuple(t for t in (tests or default_tests(module, args.function))
                                  if t.split("::")[0] not in args.exclude_tests)
                print(f"cosmic-ray on {module} ...", flush=True)
                res = run_cosmic_ray(work, module, args.timeout, tests, args.sessions,
                                     args.rerun_survivors, args.sample, args.seed,
                                     args.function, args.lines)
                line = (f"cosmic-ray {res['module']}: {res['mutants']} mutants, "
                        f"{res['killed']} killed, {res['survived']} survived, "
                        f"{res['incompetent']} incompetent ({res['filtered']} filtered out"
                        + (f", {res['outside']} outside the selected lines "
                           + ("; ".join(res["ranges"]) or "of the kept session")
                           if res["outside"] or res["ranges"] else "")
                        + (f", {res['sampled_out']} left out of the random sample"
                           if res["sampled_out"] else "") + "); "
                        f"score {100 * res['score']:.1f} % ({res['seconds']:.0f} s)")
                if res["before"] is not None:
                    b = res["before"]
                    kb, sb = b.get("killed", 0), b.get("survived", 0)
                    line += (f"; before (kept session): {kb} killed, {sb} survived, score "
                             f"{100 * kb / max(kb + sb, 1):.1f} %")
                print(line)
                print(f"  tests: {' '.join(res['tests'])}")
                out_lines += [line, f"  tests: {' '.join(res['tests'])}"]
                for op, row, text, diff in res["survivors"]:
                    print(f"  survivor: {op} at line {row}: {text}")
                    out_lines += [f"survivor: {op} at line {row}: {text}", diff, ""]
                print(res["report_tail"], flush=True)
                if args.survivors is not None:
                    args.survivors.write_text("\n".join(out_lines) + "\n")
    return 0 if all(k for _, k, _, _ in named) else 1


if __name__ == "__main__":
    raise SystemExit(main())
