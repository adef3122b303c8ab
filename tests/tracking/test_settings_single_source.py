"""TrackingSettings is the single source of the tracking defaults: the command line takes them from
the class, a TOML table reads into it and back, the campaign chain starts from it."""

from __future__ import annotations

import argparse
from dataclasses import fields

import pytest
from torsion.ingest.tracking.errors import TrackingError
from torsion.ingest.tracking.settings import DEFAULTS, TrackingSettings

# option dest of `torsion track` -> the field it sets
CLI_FIELDS = {
    "orders": "orders",
    "rpm_step": "rpm_step",
    "amplitude": "amplitude",
    "method": "method",
    "window": "window",
    "correction": "correction",
    "db": "db",
    "cut_from": "cut_from",
    "joint_neighbours": "joint_neighbours",
    "direction": "direction",
    "reference": "reference",
    "frame": "frame_s",
    "resolution": "resolution_hz",
    "revolutions": "frame_revolutions",
}


def _track_parser():
    from torsion.cli import track

    parser = argparse.ArgumentParser()
    track.register(parser.add_subparsers())
    return parser


def test_the_command_line_defaults_are_the_class_defaults():
    from torsion.cli.track import settings_from_args

    args = _track_parser().parse_args(["track", "run.csv"])
    # every option left out: exactly the class's defaults (fails when the CLI restates one)
    assert settings_from_args(args) == TrackingSettings()
    for dest, name in CLI_FIELDS.items():
        value = getattr(args, dest)
        if dest == "orders":
            value = tuple(float(o) for o in value.split(","))
        assert value == getattr(TrackingSettings(), name), dest


def test_the_command_line_follows_a_changed_class_default(monkeypatch):
    # generated, not restated: a different class default is the option's default
    from torsion.ingest.tracking import settings

    from torsion.cli.track import settings_from_args

    changed = TrackingSettings(rpm_step=2.5, method="vkf", orders=(3.0, 6.0), window="flattop")
    monkeypatch.setattr(settings, "DEFAULTS", changed)
    args = _track_parser().parse_args(["track", "run.csv"])
    assert (args.rpm_step, args.method, args.orders, args.window) == (2.5, "vkf", "3,6", "flattop")
    assert settings_from_args(args).with_() == TrackingSettings().with_(
        rpm_step=2.5, method="vkf", orders=(3.0, 6.0), window="flattop"
    )


def test_the_default_method_and_the_campaign_s():
    from torsion.workflow.campaign import DEFAULT_TRACKING

    assert TrackingSettings().method == "map"
    assert _track_parser().parse_args(["track", "run.csv"]).method == "map"
    # one default everywhere: torsion run's [tracking] starts from the class's defaults
    assert DEFAULT_TRACKING == TrackingSettings()


def test_every_field_is_documented_on_the_class():
    doc = TrackingSettings.__doc__
    for f in fields(TrackingSettings):
        assert f"\n    {f.name} :" in doc or f" {f.name}," in doc or f", {f.name} :" in doc, f.name


def test_table_round_trip_and_errors():
    chosen = TrackingSettings(orders=(3.0, 4.5), method="vkf", channels=("flywheel",), db=True)
    table = chosen.to_table()
    assert table == {"orders": [3.0, 4.5], "method": "vkf", "channels": ["flywheel"], "db": True}
    assert TrackingSettings.from_table(table) == chosen
    assert TrackingSettings().to_table() == {}
    # over a base: the table's keys only
    base = TrackingSettings(rpm_step=2.0)
    assert TrackingSettings.from_table({"method": "vkf"}, base=base) == base.with_(method="vkf")
    with pytest.raises(TrackingError, match=r"m\.toml: \[tracking\]: unknown tracking setting"):
        TrackingSettings.from_table({"oders": [3]}, "m.toml: [tracking]")
    with pytest.raises(TrackingError, match="db: expected true or false"):
        TrackingSettings.from_table({"db": "yes"})
    with pytest.raises(TrackingError, match="orders: expected a list"):
        TrackingSettings.from_table({"orders": "3,6"})
    with pytest.raises(TrackingError, match="method: expected text"):
        TrackingSettings.from_table({"method": 2})
    assert DEFAULTS == TrackingSettings()
