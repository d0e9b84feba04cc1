"""A campaign's results on disk, written run by run so that nothing finished is lost.

Layout of the output folder::

    campaign.json        the campaign (name, source, fingerprint, number of runs)
    runs.jsonl           append-only: one JSON record per finished run (ok or failed), written
                         and fsync'ed by the campaign's client as each run completes
    runs/00042/          the run's own folder: summary.json, timeseries.csv, scenario.toml
    report/              the report (Markdown, JSON, figures)

``runs.jsonl`` is the source of truth for resuming: a run with a record is finished; the last
record of an index wins (a re-run of a failed run appends a new one); a torn last line (the
process was killed mid-write) is ignored. Records hold the run's coordinates (see
:meth:`RunSpec.describe`), ``status`` ("ok" | "failed"), ``error`` and the full ``summary``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from testbench.campaign.spec import CampaignError, CampaignSpec
from testbench.results import clean_json, json_default

# summary keys that depend on the machine's timing or paths, not on the run's physics
# controller_setups_in_step: a campaign worker reuses its controller, so only its first runs set
# designs up: what a run counts depends on the worker, not on the run
VOLATILE_KEYS = ("wall_time_s", "controller_time_ms", "controller_setups_in_step", "traceback",
                 "plant", "scenario_file")


def physics_view(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without its timing- and path-dependent entries: equal for two executions of
    the same run on any executor."""
    return {k: v for k, v in summary.items() if k not in VOLATILE_KEYS}


class RunStore:
    """The output folder of one campaign."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.runs_path = self.out_dir / "runs.jsonl"
        self.campaign_path = self.out_dir / "campaign.json"

    def run_dir(self, index: int) -> Path:
        return self.out_dir / "runs" / f"{index:05d}"

    def open(self, spec: CampaignSpec, resume: bool) -> dict[int, dict[str, Any]]:
        """Prepare the folder for ``spec``; return the records already there (resume).

        Refuses a folder that holds another campaign (different fingerprint), and one that holds
        results of this campaign unless ``resume``."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.campaign_path.exists():
            old = json.loads(self.campaign_path.read_text())
            if old.get("fingerprint") != spec.fingerprint:
                raise CampaignError(
                    f"{self.out_dir} holds campaign {old.get('name')!r} (fingerprint "
                    f"{old.get('fingerprint')}), not this one ({spec.fingerprint}): the campaign "
                    "file or a scenario changed; use another --out")
        records = self.load()
        if records and not resume:
            raise CampaignError(f"{self.out_dir} already holds {len(records)} finished runs of "
                                "this campaign: pass --resume to continue, or use another --out")
        tmp = self.campaign_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(spec.as_dict(), indent=2) + "\n")
        tmp.replace(self.campaign_path)
        return records

    def append(self, record: dict[str, Any]) -> None:
        """Append one record durably (flush + fsync)."""
        line = json.dumps(clean_json(record), default=json_default, allow_nan=False)
        prefix = ""
        if self.runs_path.exists() and self.runs_path.stat().st_size > 0:
            with self.runs_path.open("rb") as fh:
                fh.seek(-1, os.SEEK_END)
                if fh.read(1) != b"\n":
                    prefix = "\n"  # a torn line from a killed writer stays on its own line
        with self.runs_path.open("a") as fh:
            fh.write(prefix + line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def load(self) -> dict[int, dict[str, Any]]:
        """The finished runs by index (last record wins; malformed lines skipped)."""
        out: dict[int, dict[str, Any]] = {}
        if not self.runs_path.exists():
            return out
        for line in self.runs_path.read_text().splitlines():
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                out[int(rec["index"])] = rec
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                continue
        return out
