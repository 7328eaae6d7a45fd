"""The files of a campaign folder: where each chunk's table goes
(``OUT/chunks/<controller>/chunk-NNNNN.csv``, :func:`chunk_path`), ``manifest.json``
(written atomically, read back, and checked to be the same campaign on resume), and the
finished campaign, :class:`CampaignResult`, as :func:`load_campaign` reads it back with its
checksums verified.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from quadsmc.integrity import IntegrityError, atomic_write, sha256_file
from quadsmc.studies.campaign_errors import CampaignError
from quadsmc.studies.montecarlo_config import DEFAULT_HEADLINE
from quadsmc.table_files import read_csv

__all__ = ["FORMAT", "CampaignResult", "check_manifest", "chunk_path", "count_failures",
           "jsonable", "load_campaign", "read_manifest", "slug", "write_json"]

#: The ``format`` of a campaign's manifest.json.
FORMAT = "quadsmc-montecarlo-1"
_IDENTITY = ("scenario", "seed", "runs", "chunk", "controllers")


def slug(name: str) -> str:
    """``name`` as a file name and Dask key part: ``+``, ``:`` and ``/`` become ``_``."""
    return name.replace("+", "_").replace(":", "_").replace("/", "_")


def chunk_path(out: Path, controller: str, k: int) -> Path:
    """The file of chunk ``k`` of ``controller`` in the campaign folder ``out``."""
    return out / "chunks" / slug(controller) / f"chunk-{k:05d}.csv"


def count_failures(table: pd.DataFrame) -> int:
    """Diverged (run, controller) simulations in a per-run metrics table."""
    return int(table.loc[table["metric"] == "diverged", "value"].sum())


def jsonable(obj):
    """``obj`` as it reads back from JSON (anything else written as its ``str``)."""
    return json.loads(json.dumps(obj, default=str))


def write_json(path: Path, obj) -> Path:
    """Write ``obj`` as indented JSON to ``path``, atomically."""
    return atomic_write(path, lambda p: p.write_text(json.dumps(obj, indent=2, default=str) + "\n"))


@dataclass
class CampaignResult:
    """A finished campaign: its tables, its manifest and where they are.

    Attributes
    ----------
    out : Path
        The campaign folder.
    runs : pandas.DataFrame
        Per-run metrics, columns ``run, controller, channel, metric, value``.
    summary : pandas.DataFrame
        :func:`~quadsmc.studies.campaign_statistics.summarize` of ``runs``.
    draws : pandas.DataFrame
        :meth:`~quadsmc.studies.draws.RunDraws.to_frame` of every run.
    manifest : dict
        Scenario, seed, runs, chunking, controllers, versions, wall time.
    """

    out: Path
    runs: pd.DataFrame
    summary: pd.DataFrame
    draws: pd.DataFrame
    manifest: dict

    @property
    def failures(self) -> int:
        """Number of (run, controller) simulations that diverged."""
        return count_failures(self.runs)

    @property
    def success(self) -> bool:
        """True when no run of any controller diverged."""
        return self.failures == 0

    @property
    def message(self) -> str:
        m = self.manifest
        return (f"{m['runs']} runs x {len(m['controllers'])} controller(s); "
                f"{self.failures} diverged")

    def to_pandas(self) -> pd.DataFrame:
        """The per-run metrics table."""
        return self.runs

    def plot(self, path=None, metrics=None):
        """Distribution plots of ``metrics`` (default the headline ones), one PNG each under
        ``path`` (default ``OUT/plots``); returns the written paths."""
        from quadsmc.report.distributions import plot_distributions

        heads = metrics or self.manifest.get("headline") or list(DEFAULT_HEADLINE)
        return plot_distributions(self.runs, heads, Path(path) if path else self.out / "plots",
                                  controllers=self.manifest["controllers"])


def read_manifest(path: Path) -> dict:
    """A campaign's manifest.json as a dict, or CampaignError naming the file and the cause."""
    from quadsmc.limits import InputFileError, read_input_file

    try:
        manifest = json.loads(read_input_file(path, "manifest", limit=64 << 20))
    except (InputFileError, ValueError, RecursionError) as exc:
        raise CampaignError(f"{path}: unreadable ({exc})") from None
    if not isinstance(manifest, dict):
        raise CampaignError(f"{path}: not a quadsmc Monte Carlo manifest; expected a JSON object")
    return manifest


def load_campaign(out) -> CampaignResult:
    """Read a finished campaign folder written by
    :func:`~quadsmc.studies.campaign.run_campaign`.

    Every file the manifest lists is checked against its SHA-256 first.

    Raises
    ------
    CampaignError
        If the folder holds no finished campaign.
    quadsmc.integrity.IntegrityError
        If a file differs from its checksum in ``manifest.json`` (the message names it).
    """
    out = Path(out)
    manifest = read_manifest(out / "manifest.json")
    if manifest.get("format") != FORMAT or manifest.get("status") != "complete":
        raise CampaignError(f"{out}: not a finished campaign (status {manifest.get('status')!r})")
    for name, entry in manifest.get("checksums", {}).items():
        path = out / name
        if not path.is_file() or sha256_file(path) != entry["sha256"]:
            raise IntegrityError(f"{path}: {'missing' if not path.is_file() else 'checksum mismatch'}"
                                 f" (manifest.json records sha256 {entry['sha256'][:12]}…); the "
                                 "campaign folder was changed after it was written")
    return CampaignResult(out=out, runs=read_csv(out / "runs.csv"),
                          summary=read_csv(out / "summary.csv"),
                          draws=read_csv(out / "draws.csv"), manifest=manifest)


def check_manifest(stored: dict, current: dict, path: Path):
    """CampaignError unless the manifest ``stored`` at ``path`` is the campaign ``current``."""
    if stored.get("format") != FORMAT:
        raise CampaignError(f"{path}: not a quadsmc Monte Carlo manifest; expected format {FORMAT!r}")
    differ = [k for k in _IDENTITY if stored.get(k) != current[k]]
    if differ:
        shown = "; ".join(f"{k}: stored {_brief(stored.get(k))}, now {_brief(current[k])}"
                          for k in differ)
        raise CampaignError(f"--resume: {path} is a different campaign ({shown}); expected the "
                            "same scenario, seed, runs, chunk and controllers")


def _brief(v) -> str:
    s = json.dumps(v, default=str)
    return s if len(s) <= 60 else s[:57] + "..."
