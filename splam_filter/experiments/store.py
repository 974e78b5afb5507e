"""The results folder of an evaluation: ``config.json`` (the resolved experiment) and ``runs.jsonl`` (one line per
finished run, appended, flushed and fsynced as each run finishes).

* Starting an evaluation in a folder whose ``config.json`` differs from the new one raises
  :class:`~splam_filter.core.errors.ResultsMismatchError` naming the differing fields: results of two
  configurations are never mixed.
* Resuming: :meth:`ResultsStore.done_keys` are the finished runs' :meth:`RunSpec.key`; the runner skips them.
* A torn last line (the process was killed mid-write) is dropped when the store is opened, so the file is
  always valid JSON lines.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable

from splam_filter.core.errors import ResultsMismatchError

CONFIG_FILE = "config.json"
RUNS_FILE = "runs.jsonl"


def _canonical(d: Any) -> Any:
    return json.loads(json.dumps(d, sort_keys=True, default=str))


def read_runs(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The records of a ``runs.jsonl`` (or of ``DIR/runs.jsonl``); a torn last line is skipped."""
    p = Path(path)
    if p.is_dir():
        p = p / RUNS_FILE
    if not p.exists():
        return []
    out = []
    for line in p.read_text().splitlines():
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a torn line (killed mid-write); dropped on the next open
    return out


class ResultsStore:
    """``DIR/config.json`` + ``DIR/runs.jsonl`` (module docstring).  ``config``: the resolved experiment
    configuration (JSON-able); compared with an existing one, written if there is none.  ``comparable``: the
    keys of ``config`` that must match (default: all but ``"machine"``, ``"started_utc"`` and ``"not_run"``)."""

    IGNORED = ("machine", "started_utc", "not_run", "workers")

    def __init__(self, out_dir: str | os.PathLike, config: dict[str, Any]) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.config = _canonical(config)
        cfg_path = self.dir / CONFIG_FILE
        if cfg_path.exists():
            try:
                old = json.loads(cfg_path.read_text())
            except json.JSONDecodeError as e:
                raise ResultsMismatchError(f"{cfg_path} is not valid JSON ({e}); move the folder away or use another --out") from None
            diff = self._diff(old, self.config)
            if diff:
                raise ResultsMismatchError(
                    f"{self.dir} holds results of another configuration ({'; '.join(diff)}); refusing to mix them. "
                    "Use another --out folder, or the same options as before to resume")
        else:
            tmp = cfg_path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(self.config, indent=2, sort_keys=True))
            os.replace(tmp, cfg_path)
        self._repair()

    def _diff(self, old: dict, new: dict) -> list[str]:
        keys = sorted((set(old) | set(new)) - set(self.IGNORED))
        return [f"{k}: {json.dumps(old.get(k))} there, {json.dumps(new.get(k))} now" for k in keys
                if old.get(k) != new.get(k)]

    @property
    def runs_path(self) -> Path:
        return self.dir / RUNS_FILE

    def _repair(self) -> None:
        """Drop a torn last line so appends start on a fresh line."""
        p = self.runs_path
        if not p.exists():
            return
        data = p.read_bytes()
        if not data or data.endswith(b"\n"):
            return
        cut = data.rfind(b"\n") + 1
        with open(p, "r+b") as f:
            f.truncate(cut)
            f.flush()
            os.fsync(f.fileno())

    def records(self) -> list[dict[str, Any]]:
        return read_runs(self.runs_path)

    def done_keys(self) -> set[str]:
        return {r["key"] for r in self.records() if "key" in r}

    def append(self, record: dict[str, Any]) -> None:
        """One JSON line, flushed and fsynced before returning."""
        line = json.dumps(record, sort_keys=True, default=str) + "\n"
        with open(self.runs_path, "a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())

    def extend(self, records: Iterable[dict[str, Any]]) -> None:
        for r in records:
            self.append(r)


__all__ = ["CONFIG_FILE", "RUNS_FILE", "ResultsStore", "read_runs"]
