"""One place, one channel: where a log measures a place twice, which channel stands for it.

A log may measure one place twice, e.g. a pickup on the flywheel (``flywheel``, V) and the
logger's own speed of it (``flywheel_speed``, rpm): a ``torsion simulate --pulses`` log carries
both for all five places. Runs, tracking, the report and the recording list each place once, so
one channel is chosen per place and the others are kept as its alternates (named in the summary
and the run's sensors sidecar, their speeds over each run in ``runs/alternates/<run>.csv``, the
run's grid and layout: :func:`write_alternates`).

The place of a channel is its sensor's ``location`` (manifest or log metadata), else its name
without a ``_speed`` suffix. The rule, first that decides:

1. the manifest: a ``[[sensors]]`` table with ``alternate = true`` makes its channel an
   alternate of its place;
2. a speed from pulses or edges (a wheel, resolving every order up to teeth/2) before a logged
   speed (a mean over the logger's sample period, and no diagnostics);
3. the channel named as the place;
4. the first by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class PlaceChoice:
    """The channel chosen for one place, its alternates, and the rule that chose it."""

    place: str
    channel: str
    alternates: list[str] = field(default_factory=list)
    rule: str = "the only channel of the place"

    def to_dict(self) -> dict[str, Any]:
        return {"channel": self.channel, "alternates": self.alternates, "rule": self.rule}


def place_of(name: str, meta: dict[str, Any]) -> str:
    """A channel's place: its sensor's location, else its name without ``_speed``."""
    location = meta.get("location")
    if isinstance(location, str) and location.strip():
        return location
    return name.removesuffix("_speed") if name.endswith("_speed") else name


def choose_places(
    speeds: dict[str, Any], metas: dict[str, dict[str, Any]]
) -> tuple[dict[str, Any], dict[str, PlaceChoice]]:
    """The speeds with one channel per place, and the choice made for every place.

    ``speeds``: channel -> speed (a :class:`ingest.speed.SpeedResult` for pulses and edges,
    another object for a logged rpm channel); ``metas``: channel -> its sensor metadata (the
    manifest's over the log's). See the module doc for the rule."""
    groups: dict[str, list[str]] = {}
    for name in speeds:
        groups.setdefault(place_of(name, metas.get(name, {})), []).append(name)
    kept: dict[str, Any] = {}
    choices: dict[str, PlaceChoice] = {}
    for place, names in groups.items():
        if len(names) == 1:
            choice = PlaceChoice(place, names[0])
        else:
            choice = _choose(place, sorted(names), speeds, metas)
        choices[place] = choice
        kept[choice.channel] = speeds[choice.channel]
    return {name: speed for name, speed in speeds.items() if name in kept}, choices


def _choose(place: str, names: list[str], speeds: dict, metas: dict) -> PlaceChoice:
    def pick(candidates: list[str], rule: str) -> PlaceChoice:
        chosen = candidates[0]
        return PlaceChoice(place, chosen, [n for n in names if n != chosen], rule)

    wanted = [n for n in names if not metas.get(n, {}).get("alternate")]
    if 0 < len(wanted) < len(names):
        if len(wanted) == 1:
            return pick(wanted, "the manifest (the others are marked alternate)")
        names_left = wanted
    else:
        names_left = names
    wheels = [n for n in names_left if hasattr(speeds[n], "edge_times_s")]
    if len(wheels) == 1:
        return pick(wheels, "a speed from pulses before a logged speed")
    pool = wheels or names_left
    if place in pool:
        return pick([place], "the channel named as the place")
    return pick(pool, "the first by name")


def write_alternates(path, grid, speeds: dict[str, Any]) -> None:
    """The alternate channels' speeds [rpm] on a run's ``grid`` (NaN outside each channel), as
    a sampled CSV like the run's own (``time [s]`` then ``<channel> [rpm]``)."""
    import numpy as np

    from .folder import write_speed_csv

    columns = {
        f"{name} [rpm]": np.interp(grid, s.time_s, s.speed_rpm, left=np.nan, right=np.nan)
        for name, s in sorted(speeds.items())
    }
    path.parent.mkdir(exist_ok=True)
    write_speed_csv(path, grid, columns)
