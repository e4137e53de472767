"""Per-dataset metadata: metric waypoint spacing and the source sampling rate.

The built-in rows follow the visualnav-transformer (GNM / ViNT / NoMaD) data config
(``metric_waypoint_spacing``, metres between consecutive waypoints). ``rate_hz`` is the rate
at which a source that stores no timestamps was sampled: the GNM-processed folders
(``<traj>/0.jpg ... traj_data.pkl``) carry none, so their timestamps are ``arange(T) / rate_hz``.
The 4 Hz default is the usual GNM processing rate; it is a configuration value, not a fact
of the data: override it per dataset with a JSON table (below) or per call
(``iter_gnm(..., rate_hz=...)``).

A JSON table extends or overrides the built-in rows::

    {"my_robot": {"spacing": 0.3, "rate_hz": 5.0},   # a new dataset (spacing required)
     "scand": {"rate_hz": 3.0}}                       # override one field of a built-in row
"""

from __future__ import annotations

import json
import math
import os
import pathlib
from dataclasses import dataclass, replace

DEFAULT_RATE_HZ = 4.0


@dataclass(frozen=True)
class DatasetInfo:
    """One dataset: ``spacing`` (metric waypoint spacing, m) and ``rate_hz`` (sampling rate
    of the source when it stores no timestamps, Hz)."""

    name: str
    spacing: float
    rate_hz: float = DEFAULT_RATE_HZ


BUILTIN: dict[str, DatasetInfo] = {
    d.name: d
    for d in (
        DatasetInfo("recon", 0.25),
        DatasetInfo("scand", 0.38),
        DatasetInfo("go_stanford", 0.12),
        DatasetInfo("tartan_drive", 0.72),
        DatasetInfo("cory_hall", 0.06),
        DatasetInfo("seattle", 0.35),
        DatasetInfo("sacson", 0.255),
    )
}

_FIELDS = ("spacing", "rate_hz")


def _positive(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{what} must be a positive finite number, got {value!r}")
    return float(value)


def load_table(table_path: str | os.PathLike | None = None) -> dict[str, DatasetInfo]:
    """The built-in table, extended / overridden by the JSON file ``table_path`` if given."""
    table = dict(BUILTIN)
    if table_path is None:
        return table
    path = pathlib.Path(table_path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot read dataset table ({e})") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: dataset table must be a JSON object "
                         '{"name": {"spacing": .., "rate_hz": ..}}')
    for name, row in raw.items():
        if not isinstance(row, dict):
            raise ValueError(f"{path}: entry {name!r} must be an object with "
                             f"keys {list(_FIELDS)}")
        unknown = sorted(set(row) - set(_FIELDS))
        if unknown:
            raise ValueError(f"{path}: entry {name!r} has unknown keys {unknown} "
                             f"(allowed: {list(_FIELDS)})")
        vals = {k: _positive(row[k], f"{path}: {name}.{k}") for k in _FIELDS if k in row}
        if name in table:
            table[name] = replace(table[name], **vals)
        elif "spacing" not in vals:
            raise ValueError(f"{path}: new dataset {name!r} needs a 'spacing'")
        else:
            table[name] = DatasetInfo(name, **vals)
    return table


def dataset_info(name: str, table_path: str | os.PathLike | None = None) -> DatasetInfo:
    """The row for ``name``; ValueError listing the known names if there is none."""
    table = load_table(table_path)
    if name not in table:
        raise ValueError(f"unknown dataset {name!r}; known: {', '.join(sorted(table))} "
                         "(add it with a JSON table: "
                         '{"name": {"spacing": .., "rate_hz": ..}})')
    return table[name]
