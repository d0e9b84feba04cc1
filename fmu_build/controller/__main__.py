"""``python -m fmu_build.controller``: build GCMPC_DAS-fmi2.fmu, GCMPC_DAS-fmi3.fmu and
libgcmpc_das from the default controller's schedule (see :mod:`fmu_build.controller.build`);
``--scenario NAME``: from the controller ``gcmpc-bench run NAME`` designs (the scenario's box
and step, the plant interface's vehicle) into ``build/fmus/NAME/`` and
``build/libgcmpc_das-NAME/`` (a scenario file: its stem; :func:`scenario_part`);
``--set KEY=VALUE`` (repeatable, the parser of ``gcmpc-bench run --set``): a controller setting
over :data:`~fmu_build.controller.export.C_SETTINGS`, e.g. ``--set horizon=8`` into
``build/fmus/horizon8/`` and ``build/libgcmpc_das-horizon8/`` (with ``--scenario slalom``:
``slalom-horizon8``; :func:`settings_suffix`, :func:`default_dirs`)."""

from __future__ import annotations

import argparse
import hashlib
import re
import sys
from pathlib import Path
from typing import Any

from fmu_build.build import REPO_ROOT, FmuBuildError
from fmu_build.controller.build import (
    build_controller,
    c_settings,
    default_controller,
    scenario_controller,
)
from gcmpc_fmu.settings_arg import parse_settings
from gcmpc_fmu.threads import single_blas_thread

PROG = "fmu_build.controller"
# make_controller's object keywords: no VALUE of --set is one
OBJECT_KEYS = ("spec", "settings", "schedule")


# the texts of repr(value) that start with a letter: a string with one of them is given as its repr
_LETTER_REPRS = frozenset({"None", "True", "False", "inf", "nan", "infj", "nanj"})


def _value_text(value: Any) -> str:
    """``value`` as text, one text per value: a string of a letter then letters, digits,
    ``_``, ``.``, ``-`` as itself (``polygon``, ``mid-step``) unless it is the text of another
    value (``None``, ``inf``), anything else as its ``repr`` (``8``, ``None``, ``'None'``,
    ``[0.5, 1]``): a ``repr`` that starts with a letter is one of ``_LETTER_REPRS``, a string's
    ``repr`` starts with a quote."""
    if isinstance(value, str) and re.fullmatch(r"[A-Za-z][A-Za-z0-9_.\-]*", value) \
            and value not in _LETTER_REPRS:
        return value
    return repr(value)


def _escape(text: str, keep: bytes = rb"[A-Za-z0-9.]") -> str:
    """Every byte of ``text`` (UTF-8) outside ``keep`` (default [A-Za-z0-9.]) as ``_XX``
    (upper-case hex)."""
    return "".join(chr(b) if re.fullmatch(keep, bytes([b])) else f"_{b:02X}"
                   for b in text.encode())


def settings_suffix(settings: dict[str, Any]) -> str:
    """The folder-name part of ``settings``: ``KEYvalue`` per key, keys sorted, joined by
    ``-`` (``{"horizon": 8}`` -> ``horizon8``; ``{"qp_norm": "polygon", "horizon": 10}`` ->
    ``horizon10-qp_normpolygon``). One name per settings: the value's text (:func:`_value_text`)
    has every character outside [A-Za-z0-9.] escaped as ``_XX`` (``_`` and ``-`` included), so
    that ``-`` only separates items and an escape is ``_`` + an upper-case hex digit, while a
    setting key that starts with another key continues it by ``_`` + a lower-case letter
    (``deadline`` / ``deadline_clock``; tests/test_controller_build_cli.py checks the keys)."""
    return "-".join(f"{k}{_escape(_value_text(settings[k]))}" for k in sorted(settings))


# a folder name past NAME_MAX characters is cut to its first NAME_MAX and "-" + HASH_HEX hex
# digits of its full text's sha256: 13 + NAME_MAX + 17 = 150 bytes with "libgcmpc_das-", below
# the 255-byte name limit of the usual file systems
NAME_MAX = 120
HASH_HEX = 16


def scenario_part(scenario: str) -> str:
    """The folder-name part of ``--scenario``: a bundled name (``slalom``) or a file's stem
    (``path/to/myslalom.toml`` -> ``myslalom``), every character outside [A-Za-z0-9._] and a
    leading ``.`` as ``_XX``, so that it holds no ``-`` (the first ``-`` of a folder name ends
    it) and no folder separator, and is never ``.`` or ``..``."""
    text = _escape(Path(scenario).stem, rb"[A-Za-z0-9._]")
    return "_2E" + text[1:] if text.startswith(".") else text


def folder_name(name: str) -> str:
    """``name`` itself up to :data:`NAME_MAX` characters; a longer one as its first NAME_MAX
    characters, ``-`` and the first :data:`HASH_HEX` hex digits of its sha256 (so the cut name
    is longer than any uncut one, and two cut names share a folder only if their sha256 do)."""
    if len(name) <= NAME_MAX:
        return name
    return f"{name[:NAME_MAX]}-{hashlib.sha256(name.encode()).hexdigest()[:HASH_HEX]}"


def default_dirs(scenario: str | None, settings: dict[str, Any]) -> tuple[Path, Path] | None:
    """The default (FMU folder, library folder) of a build of ``scenario`` (None: the default
    controller) with ``settings``, always under build/: ``build/fmus/NAME`` and
    ``build/libgcmpc_das-NAME``, NAME the scenario's part (:func:`scenario_part`) and the
    settings' (:func:`settings_suffix`) joined by ``-``, shortened past :data:`NAME_MAX`
    characters (:func:`folder_name`); None for the plain build (build/fmus, build/libgcmpc_das)."""
    parts = (scenario_part(scenario) if scenario is not None else None,
             settings_suffix(settings) if settings else None)
    name = folder_name("-".join(p for p in parts if p))
    if not name:
        return None
    return REPO_ROOT / "build" / "fmus" / name, REPO_ROOT / "build" / f"libgcmpc_das-{name}"


def _check_budget(settings: dict[str, Any]) -> None:
    """``deadline_clock`` is the FMU's run-time parameter only (it starts on the thread's CPU
    clock; its importer sets it); ``deadline`` [s], its start value, is checked by the build."""
    if "deadline_clock" in settings:
        raise ValueError("--set deadline_clock: the FMU's clock is a run-time parameter "
                         "(deadline_clock, 0: CPU, 1: wall), set by its importer; the build's "
                         "start value is the CPU clock")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fmu_build.controller",
                                 description="Build the GCMPC_DAS controller FMUs (FMI 2.0 / 3.0 "
                                             "co-simulation) and libgcmpc_das.")
    ap.add_argument("--out-dir", default=None,
                    help="FMU folder (default build/fmus, or build/fmus/<scenario>-<settings>)")
    ap.add_argument("--lib-dir", default=None,
                    help="library folder (default build/libgcmpc_das, or "
                         "build/libgcmpc_das-<scenario>-<settings>)")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--scenario", default=None,
                    help="build for this bench scenario's controller (its box and step) "
                         "instead of the default one")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a controller setting (DasSettings / DesignSpec field; VALUE JSON or a "
                         "Python literal), repeatable, e.g. --set horizon=8; the settings the "
                         "C step implements (backup=None, terminal='none') cannot be changed")
    args = ap.parse_args(argv)
    try:
        settings = parse_settings(args.set)
        objects = [k for k in OBJECT_KEYS if k in settings]
        if objects:
            raise ValueError(f"--set {objects[0]}: {', '.join(OBJECT_KEYS)} are objects, not "
                             "settings (give their fields, e.g. --set horizon=8)")
        c_settings(settings)  # a C_SETTINGS key with another value: refused before any design
        _check_budget(settings)
    except (ValueError, FmuBuildError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    out_dir, lib_dir = args.out_dir, args.lib_dir
    dirs = default_dirs(args.scenario, settings)
    if dirs is not None:
        out_dir = out_dir or str(dirs[0])
        lib_dir = lib_dir or str(dirs[1])
    with single_blas_thread():
        try:  # the controller: a setting it refuses (unknown key, bad value) is one line
            ctrl = (scenario_controller(args.scenario, settings) if args.scenario is not None
                    else default_controller(settings))
        except FmuBuildError as exc:
            print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
            return 1
        try:  # the export (a setting the exporter refuses: one line) and the build
            res = build_controller(out_dir, lib_dir, force=args.force, controller=ctrl)
        except FmuBuildError as exc:
            shown = f" (--set {', '.join(args.set)})" if args.set else ""
            print(f"{PROG}: error: {exc}{shown}", file=sys.stderr)
            return 1
        except (TypeError, OverflowError) as exc:
            # DAQP's own refusal of a solver option the settings' check let through (it checks
            # names, types and ranges): one line; the same error without them is a bug, with
            # its traceback
            if "solver_options" not in settings:
                raise
            print(f"{PROG}: error: --set solver_options={settings['solver_options']!r}: the "
                  f"solver refused an option: {_one_line(exc)}", file=sys.stderr)
            return 1
        except OSError as exc:  # a folder that cannot be made or written (--out-dir, --lib-dir)
            print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
            return 1
    print(res.describe(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
