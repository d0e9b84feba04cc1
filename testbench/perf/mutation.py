"""Mutation run of the GCMPC library's guarantee code (issue #11 item 6; not part of CI).

    python -m testbench.perf.mutation               # named mutants + cosmic-ray on margins.py
    python -m testbench.perf.mutation --named-only  # the three named mutants only (~1 min)
    python -m testbench.perf.mutation --module gcmpc_fmu/gcmpc/riccati.py

Needs the optional extra ``mutation`` (``pip install -e .[mutation]``: cosmic-ray).

Everything runs on a copy of the package and the tests in a temporary directory (the work tree is
never mutated). Two parts:

1. **Named mutants**, the three of the issue, applied as exact source edits (the run stops with
   an error if the source they edit has changed, so they cannot silently become no-ops):
   "no margins" (every tightening coefficient zero), "no error growth" (Cphi = I: the bound
   ||w_k|| <= phi_k + sum rho ||w_j|| replaced by ||w_k|| <= phi_k), "no theta < 1 cost
   correction" (cost_coef = 0). Each must make the guarantee tests fail ("killed").
2. **cosmic-ray** (its operators less the trivially killed ones, ``EXCLUDED``) on one module,
   default ``gcmpc_fmu/gcmpc/margins.py``, with the same test command (``pytest -x``: a mutant
   is killed at its first failing test);
   the report gives the number of mutants, the killed / survived / incompetent counts and the
   score = killed / (killed + survived), and lists the survivors.

The test command is the guarantee tests: ``tests/test_guarantee_bounds.py`` and
``tests/test_gcmpc_guarantees.py``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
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


def _pytest_cmd() -> list[str]:
    return [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *TESTS]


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


def run_cosmic_ray(work: Path, module: str, timeout: float) -> dict[str, object]:
    """cosmic-ray init + baseline + exec on ``module`` in a copy; the counts of the session."""
    tree = work / "cosmic-ray"
    _copy_tree(tree)
    bindir = Path(sys.executable).parent
    cr = str(bindir / "cosmic-ray")
    cmd = " ".join(_pytest_cmd()[1:])
    cfg = tree / "cosmic-ray.toml"
    cfg.write_text(
        "[cosmic-ray]\n"
        f'module-path = "{module}"\n'
        f"timeout = {timeout}\n"
        "excluded-modules = []\n"
        f'test-command = "{Path(sys.executable).as_posix()} {cmd}"\n\n'
        "[cosmic-ray.distributor]\n"
        'name = "local"\n\n'
        "[cosmic-ray.filters.operators-filter]\n"
        f"exclude-operators = {EXCLUDED!r}\n".replace("'", '"'))
    session = tree / "session.sqlite"
    env = _env(tree)
    subprocess.run([cr, "init", str(cfg), str(session)], cwd=tree, env=env, check=True)
    subprocess.run([str(bindir / "cr-filter-operators"), str(session), str(cfg)], cwd=tree,
                   env=env, check=True)
    base = subprocess.run([cr, "baseline", str(cfg)], cwd=tree, env=env, capture_output=True,
                          text=True)
    if base.returncode != 0:
        raise SystemExit(f"cosmic-ray baseline failed (the unmutated tests fail):\n{base.stdout}"
                         f"\n{base.stderr}")
    t0 = time.perf_counter()
    subprocess.run([cr, "exec", str(cfg), str(session)], cwd=tree, env=env, check=True)
    dt = time.perf_counter() - t0
    con = sqlite3.connect(session)
    rows = [(a, b, str(c or "").lower(), str(d or "")) for a, b, c, d in con.execute(
        "SELECT m.operator_name, m.start_pos_row, r.test_outcome, r.worker_outcome "
        "FROM mutation_specs m JOIN work_results r ON m.job_id = r.job_id").fetchall()]
    skipped = [r for r in rows if r[3].lower() == "skipped"]
    rows = [r for r in rows if r[3].lower() != "skipped"]
    con.close()
    killed = sum(1 for r in rows if r[2] == "killed")
    survived = [r for r in rows if r[2] == "survived"]
    incompetent = sum(1 for r in rows if r[2] == "incompetent")
    report = subprocess.run([str(bindir / "cr-report"), str(session)], cwd=tree, env=env,
                            capture_output=True, text=True).stdout
    return {"module": module, "mutants": len(rows), "filtered": len(skipped), "killed": killed,
            "survived": len(survived), "incompetent": incompetent,
            "score": killed / max(killed + len(survived), 1), "seconds": dt,
            "survivors": [(r[0], r[1]) for r in survived], "report_tail":
            "\n".join(report.strip().splitlines()[-4:])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--module", default=MARGINS, help="module for cosmic-ray (path)")
    ap.add_argument("--named-only", action="store_true", help="skip the cosmic-ray part")
    ap.add_argument("--timeout", type=float, default=120.0, help="s per mutant (cosmic-ray)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="gcmpc-mutation-") as tmp:
        work = Path(tmp)
        print(f"named mutants (tests: {' '.join(TESTS)})")
        named = run_named(work)
        if not args.named_only:
            if shutil.which("cosmic-ray", path=str(Path(sys.executable).parent)) is None:
                raise SystemExit("cosmic-ray is not installed: pip install -e .[mutation]")
            print(f"cosmic-ray on {args.module} ...", flush=True)
            res = run_cosmic_ray(work, args.module, args.timeout)
            print(f"cosmic-ray {res['module']}: {res['mutants']} mutants, {res['killed']} killed, "
                  f"{res['survived']} survived, {res['incompetent']} incompetent "
                  f"({res['filtered']} filtered out); "
                  f"score {100 * res['score']:.1f} % ({res['seconds']:.0f} s)")
            for op, line in res["survivors"]:
                print(f"  survivor: {op} at line {line}")
            print(res["report_tail"])
    return 0 if all(k for _, k, _, _ in named) else 1


if __name__ == "__main__":
    raise SystemExit(main())
