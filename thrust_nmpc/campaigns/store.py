"""Where a campaign's results live: a folder that results stream into as tasks finish, and from
which an interrupted campaign resumes.

Layout of ``DIR``:

* ``campaign.json`` — the campaign's name, its description (``spec``), the number of tasks and
  its fingerprint (a hash of the name, the spec and every task key).  A folder holding another
  campaign (another fingerprint) is refused, so results of two campaigns never mix;
* ``parts/part-<run>-<n>.parquet`` — the rows of finished tasks, one small Parquet file per flush,
  each written to a temporary name and renamed, so a file is either complete or absent even when
  the process is killed.  Every row carries ``task`` (the key), ``error`` (empty, or the message
  of a task that raised), ``task_s`` (seconds inside the task) and ``worker``;
* ``<name>.parquet`` (and ``<name>.csv`` on request) — every row, in task order, written by
  :meth:`CampaignStore.consolidate` at the end of a run (also an interrupted one).

A task is done when a part holds a row with its key; with ``retry_errors`` the keys whose rows
are errors count as not done, and their new rows supersede the old ones (the last part wins).
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path

import pandas as pd

from ..errors import ParameterError

META_COLUMNS = ["task", "error", "task_s", "worker"]


class CampaignStore:
    """The result folder of one campaign (module doc)."""

    def __init__(self, path: str | Path, name: str, fingerprint: str, spec: dict, n_tasks: int,
                 restart: bool = False):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise ParameterError(f"out={str(self.path)!r} exists and is not a directory")
        self.parts = self.path / "parts"
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ParameterError(f"out={str(self.path)!r}: cannot create the directory ({exc.strerror})") from None
        self.name, self.fingerprint = name, fingerprint
        meta = self.path / "campaign.json"
        if meta.exists():
            try:
                old = json.loads(meta.read_text())
            except (OSError, ValueError):
                old = {}
            if old.get("fingerprint") != fingerprint:
                if not restart:
                    raise ParameterError(
                        f"out={str(self.path)!r} holds another campaign ({old.get('name', '?')!r}, fingerprint "
                        f"{str(old.get('fingerprint', '?'))[:12]}); give another folder, or restart=True "
                        "(--restart) to discard its results")
                self.clear()
        meta.write_text(json.dumps({"name": name, "fingerprint": fingerprint, "n_tasks": n_tasks, "spec": spec},
                                   indent=1, default=str))
        self.run = uuid.uuid4().hex[:8]
        self._seq = 0

    def clear(self) -> None:
        for p in self.parts.glob("*.parquet"):
            p.unlink()

    def _part_files(self) -> list[Path]:
        return sorted(self.parts.glob("part-*.parquet"), key=lambda p: p.stat().st_mtime_ns)

    def done_keys(self, retry_errors: bool = False) -> set[str]:
        """Keys of the tasks with rows in the folder (module doc)."""
        import pyarrow.parquet as pq
        status: dict[str, bool] = {}
        for p in self._part_files():
            t = pq.read_table(p, columns=["task", "error"]).to_pandas()
            for key, err in zip(t["task"], t["error"]):
                status[key] = bool(err)
        return {k for k, failed in status.items() if not (retry_errors and failed)}

    def flush(self, rows: list[dict]) -> Path | None:
        """Write ``rows`` as one new part (atomically)."""
        if not rows:
            return None
        self._seq += 1
        final = self.parts / f"part-{self.run}-{self._seq:06d}.parquet"
        tmp = final.with_suffix(".tmp")
        _to_parquet(pd.DataFrame(rows), tmp)
        os.replace(tmp, final)
        return final

    def table(self, order: list[str] | None = None) -> pd.DataFrame:
        """Every row of the folder; for a key present in several parts, the last part's rows; in
        the order of the keys ``order`` when given."""
        frames = []
        for i, p in enumerate(self._part_files()):
            df = pd.read_parquet(p)
            df["_part"] = i
            frames.append(df)
        if not frames:
            return pd.DataFrame(columns=META_COLUMNS)
        df = pd.concat(frames, ignore_index=True)
        last = df.groupby("task")["_part"].transform("max")
        df = df[df["_part"] == last].drop(columns="_part")
        if order is not None:
            rank = {k: i for i, k in enumerate(order)}
            df = df.assign(_rank=df["task"].map(rank)).sort_values("_rank", kind="stable").drop(columns="_rank")
        return df.reset_index(drop=True)

    def consolidate(self, order: list[str] | None = None, csv: bool = False) -> pd.DataFrame:
        """Write ``<name>.parquet`` (and ``<name>.csv``) with :meth:`table`; return it."""
        df = self.table(order)
        _to_parquet(df, self.path / f"{self.name}.parquet")
        if csv:
            df.to_csv(self.path / f"{self.name}.csv", index=False)
        return df


def _to_parquet(df: pd.DataFrame, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), path)
