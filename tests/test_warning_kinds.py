"""Warnings ranked by consequence (torsion.warning_kinds): texts the workbench writes today,
copied from a demo run's warnings.txt and from the code that writes them, each with the kind an
engineer gives it (a dropped target changes the result; a bridged dropout is data; a target the
fidelity cannot predict is a note)."""

from __future__ import annotations

import pytest

from torsion.warning_kinds import DATA, NOTE, OTHER, RESULT, classify, group, relative

KNOWN = [
    (
        "calibration: run t08_full_tipin_t01: out/ingest/runs/t08_full_tipin_t01.csv: shuffle "
        "estimate 1.95 Hz rejected (not consistent over the window (frequency 4.2 %, damping 7 % "
        "apart on its first three quarters); 2.3 cycles < 3): no shuffle target",
        RESULT,
        "targets dropped",
    ),
    (
        "calibration: case g10_9000kg_wot_tipin: no trustworthy shuffle estimate; no shuffle "
        "target",
        RESULT,
        "targets dropped",
    ),
    ("run g10_full_wot_r01: not tracked: no gearbox_input channel", RESULT, "runs dropped"),
    ("joint fit: damper.main_stiffness at a bound (widen --bounds)", RESULT, "fit at a bound"),
    (
        "g10_48400kg_wot: order 3 peak at flywheel +4.2 sigma (measured 70.2 rpm, predicted 80.1)",
        RESULT,
        "misfit",
    ),
    ("case g12_48400kg_wot: pickup gap; its targets are suspect", RESULT, "sensor not trusted"),
    (
        "logs/g10_full_wot.mcap: channel 'gearbox_input': 1 missing pulses (dropouts) bridged, "
        "first at 3.009323 s",
        DATA,
        "dropouts",
    ),
    (
        "logs/g10_full_wot.mcap: channel 'rear_axle': 3 irregular tooth intervals (more than 10% "
        "off the running median) left as measured, first at 4.423736 s",
        DATA,
        "irregular teeth",
    ),
    (
        "logs/g06_full_wot.mcap: channel 'gearbox_output': engine orders this run cannot separate "
        "from tooth-pitch harmonics of this shaft (speed 0.1531 x engine, 128-tooth wheel)",
        DATA,
        "tooth spacing",
    ),
    (
        "measured tracking of g06_full_wot_r01: the sweep (768 rpm/s) is too fast to separate the "
        "engine half orders next to 3 at 665 rpm: they are not tracked jointly and may leak in",
        DATA,
        "sweep rate",
    ),
    (
        "calibration: order 3 peak at rear_axle cannot be predicted at fidelity 'corrected' "
        "(behind the gearbox the pickup's pitch compensation is not simulated); not used in 6 "
        "case(s)",
        NOTE,
        "targets the fidelity cannot predict",
    ),
    ("something no rule knows", DATA, OTHER),
]


@pytest.mark.parametrize(("text", "kind", "category"), KNOWN)
def test_each_warning_gets_the_kind_an_engineer_gives_it(text, kind, category):
    found = classify(text)
    assert (found.kind, found.category) == (kind, category)
    assert found.severity == {RESULT: 3, DATA: 2, NOTE: 1}[kind]


def test_groups_come_result_first_with_counts_per_category():
    texts = [t for t, _, _ in KNOWN] + [KNOWN[0][0]]  # a repeated text counts once
    groups = group(reversed(texts))
    assert [g.kind for g in groups] == [RESULT, DATA, NOTE]
    assert sum(len(g.items) for g in groups) == len(KNOWN)
    assert groups[0].headline() == (
        "6 result warnings: targets dropped 2, fit at a bound 1, misfit 1, runs dropped 1, "
        "sensor not trusted 1"
    )
    assert groups[2].headline() == "1 note: targets the fidelity cannot predict 1"


def test_paths_under_the_campaign_are_written_relative_to_it():
    text = "/data/c/logs/a.mcap: x; /data/c/out/ingest/runs/r.csv: y; /elsewhere/b.mcap"
    assert relative(text, ["/data/c", "/data/c/out"]) == (
        "logs/a.mcap: x; ingest/runs/r.csv: y; /elsewhere/b.mcap"
    )
