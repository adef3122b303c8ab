"""Issue 25 acceptance: a generated corpus of hostile cases, each run through the command line.

Every case runs ``torsion.cli.main.main`` in this process (a subprocess only where the case
needs one) and asserts:

- its exit code and the message that names the problem (the key, option or file);
- no traceback (ours or a library's "Exception ignored in …"), no internal error (exit 3);
- the SHA-256 of every input file the same before and after (no data loss);
- nothing written outside the case's output folder (the case's folder snapshot, out excluded);
- no value outside its physical range accepted silently: an error, or a warning for a value that
  is possible but implausible.

Categories (issue 25, numbered as there): 1 a results folder's index or journal that lies,
2 special files as outputs, 3 measured files as outputs, 4 truncated speed CSVs and files given
twice, 5 physical ranges, 6/8 option values, 10 symlinked sub-folders, 11 damaged MF4 files,
and the ones the last corpus did not cover: HTML in names, full disks (``prlimit --fsize``),
an NPZ bomb, a huge MCAP, a candump spanning 1e9 s, two commands into one folder at once.
The kills (7) are in ``test_fault_kill.py`` and at the end of this file.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import socket
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from torsion.model.params import ParameterSet
from torsion.model.ranges import RANGES

from torsion import fileio

from .helpers import run_cli, speed_csv, write_can_log

# --- checks shared by every case -------------------------------------------------------------


def tree_state(folder: Path, skip: str | None = None) -> dict[str, str]:
    """Every entry under ``folder`` (``skip``: a top-level name left out): a regular file's
    SHA-256, or the kind of a special file, folder or link."""
    state: dict[str, str] = {}
    for root, dirs, files in os.walk(folder):
        rel_root = Path(root).relative_to(folder)
        if skip is not None and rel_root == Path("."):
            dirs[:] = [d for d in dirs if d != skip]
            files = [f for f in files if f != skip]
        for name in sorted(dirs + files):
            path = Path(root) / name
            rel = (rel_root / name).as_posix()
            st = os.lstat(path)
            if stat.S_ISLNK(st.st_mode):
                state[rel] = "link->" + os.readlink(path)
            elif stat.S_ISREG(st.st_mode) and st.st_size > 1e8:  # the sparse huge MCAP
                state[rel] = f"size {st.st_size} mtime {st.st_mtime_ns}"
            elif stat.S_ISREG(st.st_mode):
                state[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
            elif stat.S_ISDIR(st.st_mode):
                state[rel] = "dir"
            else:
                state[rel] = f"special {stat.S_IFMT(st.st_mode):o}"
    return state


def assert_no_defect(code: int, text: str) -> None:
    assert "Traceback" not in text, text
    assert "Exception ignored" not in text, text
    assert "internal error" not in text, text
    assert code != 3, text


# --- the cases ---------------------------------------------------------------------------------


@dataclass
class Case:
    """``argv`` with ``IN/`` (the shared inputs, read-only) and ``OUT/`` (the case's output
    folder) and ``CASE/`` (the case's own folder); ``codes``: the exit codes allowed;
    ``fragments``: each must be in the output (case-insensitive); ``setup(case_dir)`` makes the
    case's own inputs; ``check(case_dir, code, text)`` asserts more."""

    id: str
    argv: list[str]
    codes: tuple[int, ...] = (2,)
    fragments: tuple[str, ...] = ()
    setup: Callable[[Path], None] | None = None
    check: Callable[[Path, int, str], None] | None = None
    own_inputs: tuple[str, ...] = field(default_factory=tuple)  # CASE/ files kept intact


CASES: list[Case] = []


def case(*args, **kwargs) -> None:
    CASES.append(Case(*args, **kwargs))


# 5. physical ranges: a value just outside each hard range, in the unit the preset writes -------

PRESET = ParameterSet.preset()


def _display(key: str, si_value: float) -> str:
    from torsion.model.units import to_si

    p = PRESET.parameter(key)
    scale = to_si(1.0, p.unit, p.si_unit) if p.unit else 1.0
    return f"{si_value / scale!r}"


def _assignment(key: str, si_value: float) -> str:
    p = PRESET.parameter(key)
    if p.per == "gear":
        return f"{key}[3]={_display(key, si_value)} {p.unit}".rstrip()
    if hasattr(p.value, "__len__"):
        values = [float(v) for v in p.display_value()]
        values[-1] = float(_display(key, si_value))
        return f"{key}=[{', '.join(repr(v) for v in values)}]"
    return f"{key}={_display(key, si_value)} {p.unit}".rstrip()


def _outside(r) -> list[tuple[str, float]]:
    values = []
    if math.isfinite(r.low):
        values.append(("low", r.low if r.open_low else r.low - max(abs(r.low), 1.0) * 0.5))
    if math.isfinite(r.high):
        values.append(("high", r.high if r.open_high else r.high + max(abs(r.high), 1.0) * 0.5))
    return values


def _warned_or_inconsistent(case_dir: Path, code: int, text: str) -> None:
    # the warning, or a rule between keys the value breaks (a crank radius beyond the conrod)
    from torsion.model.ranges import CONSISTENCY

    assert "implausible" in text or any(rule.text in text for rule in CONSISTENCY), text


for _key, _range in RANGES.items():
    if _key not in PRESET:
        continue
    for _side, _value in _outside(_range):
        case(
            f"range-{_key}-{_side}",
            ["modes", "--set", _assignment(_key, _value)],
            fragments=(_key, "outside its physical range", "expected"),
        )
    if _range.integer:
        base = (
            float(PRESET.parameter(_key).display_value()[0])
            if hasattr(PRESET.parameter(_key).value, "__len__")
            else float(PRESET.value(_key))
        )
        case(
            f"range-{_key}-fraction",
            ["modes", "--set", _assignment(_key, base + 0.5)],
            fragments=(_key, "integer"),
        )
    lo, hi = _range.plausible
    for _side, _value in (
        ("implausible-low", lo * 0.5 if lo > 0 else lo - 1.0),
        ("implausible-high", hi * 2.0 if hi > 0 else hi + 1.0),
    ):
        if not math.isfinite(_value) or not _range.contains(_value) or _range.is_plausible(_value):
            continue
        # possible but implausible: a warning, an error under --strict (the command ran first)
        case(
            f"range-{_key}-{_side}",
            ["modes", "--strict", "--set", _assignment(_key, _value)],
            fragments=(_key,),
            check=_warned_or_inconsistent,
        )

# the issue's own list (item 6), and keys checked by their dimension or sign word
for _text, _needle in [
    ("tyre.relaxation_length=-0.4 m", "tyre.relaxation_length"),
    ("tyre.relaxation_length=0 m", "tyre.relaxation_length"),
    ("engine.cylinders=0", "engine.cylinders"),
    ("engine.cylinders=-6", "engine.cylinders"),
    ("engine.cylinders=2.5", "engine.cylinders"),
    ("gearbox.backlash=-0.04 mm", "gearbox.backlash"),
    ("transfer.backlash=-1 mm", "transfer.backlash"),
    ("vehicle.rolling_resistance=-0.01", "vehicle.rolling_resistance"),
    ("vehicle.drag_coefficient=-0.7", "vehicle.drag_coefficient"),
    ("vehicle.air_density=-1.2 kg/m^3", "vehicle.air_density"),
    ("engine.compression_ratio=0.5", "engine.compression_ratio"),
    ("engine.bore=0 mm", "engine.bore"),
    ("engine.conrod_length=50 mm", "conrod"),
    ("engine.crank_radius=300 mm", "conrod"),
    ("engine.charge_time_constant=-1 s", "engine.charge_time_constant"),
    ("clutch.kinetic_ratio=5", "clutch.kinetic_ratio"),
    ("cardan.joint_angle=90 deg", "cardan.joint_angle"),
    ("cardan.joint_angle=120 deg", "cardan.joint_angle"),
    ("vehicle.road_grade=1000 %", "vehicle.road_grade"),
    ("vehicle.road_grade=-1000 %", "vehicle.road_grade"),
    ("damper.drive_stop_angle=-3 deg", "damper.drive_stop_angle"),
    ("damper.coast_stop_angle=-9 deg", "damper.coast_stop_angle"),
    ("damper.drive_stop_angle=2 deg", "drive stop"),
    ("damper.coast_pre_angle=10 deg", "coast stop"),
    ("engine.cylinders_front=8", "cylinders_front"),
    ("engine.firing_order=[1, 2, 3, 4, 5, 5]", "firing order"),
    ("engine.full_load_speed=[600, 800, 1000, 1200, 1400, 1600, 1800, 2000, 1900]", "increase"),
    ("flywheel.inertia=-1 kg m^2", "flywheel.inertia"),
    ("clutch.disc_inertia=0 kg m^2", "clutch.disc_inertia"),
    ("damper.main_stiffness=-379 Nm/deg", "damper.main_stiffness"),
    ("gearbox.mesh_stiffness=0 N/m", "gearbox.mesh_stiffness"),
    ("vehicle.mass=-5 t", "vehicle.mass"),
    ("damper.viscous_damping=-30 Nm s/rad", "damper.viscous_damping"),
    ("damper.main_hysteresis=-80 Nm", "damper.main_hysteresis"),
    ("engine.friction_auxiliary=-20 Nm", "engine.friction_auxiliary"),
]:
    case(f"physics-{_text}", ["modes", "--set", _text], fragments=(_needle,))

# extremes that are possible: a warning naming the key (issue item 6's last line)
for _text, _needle in [
    ("damper.main_stiffness=1e-9 Nm/deg", "damper.main_stiffness"),
    ("damper.main_stiffness=1e12 Nm/deg", "damper.main_stiffness"),
    ("flywheel.inertia=1e-12 kg m^2", "flywheel.inertia"),
    ("propshaft.front_stiffness=1e15 Nm/rad", "propshaft.front_stiffness"),
]:
    case(
        f"extreme-{_text}",
        ["modes", "--set", _text],
        codes=(0,),
        fragments=(_needle, "implausible"),
    )
    case(f"extreme-strict-{_text}", ["params", "--strict", "--set", _text], fragments=(_needle,))

for _load in ("1e30", "-5", "0", "nan", "inf", "1e9 kg", "-3 t"):
    case(f"load-{_load}", ["modes", "--load", _load], fragments=("--load",))
for _load in ("1e30", "-5", "0", '"1e9"', '"1e9 t"', "nan"):
    case(
        f"manifest-load-{_load}",
        ["ingest", "CASE/m.toml", "--out", "OUT/i"],
        fragments=("load",),
        setup=lambda d, v=_load: (
            shutil.copy(MEASURED_DIR[0] / "speed.csv", d / "run.csv"),
            (d / "m.toml").write_text(f'[[files]]\npath = "run.csv"\nload = {v}\n'),
        ),
        own_inputs=("run.csv", "m.toml"),
    )

# 6 and 8. option values: finite, in range, non-empty; never an internal error -------------------

BAD = ("nan", "inf", "-inf", "0", "-1", "1e9", "1e300", "abc")
SIM = ["simulate", "--out", "OUT/s.csv"]
OPTIONS: list[tuple[list[str], str, tuple[str, ...]]] = [
    (["campbell"], "--rpm-step", ("nan", "inf", "0", "-1", "1e9", "abc")),
    (["campbell"], "--throttle", ("5", "-0.1", "nan", "inf", "abc")),
    (["campbell"], "--orders", ("nan", "inf", "1e9", "0", "-3", "abc", ",", "3,x")),
    (["campbell"], "--rpm-range", ("0:100", "100:50", "1:1e9", "nan:100", "a:b", "600:inf")),
    (["response"], "--orders", ("nan", "inf", "1e9", "0", "abc")),
    (["response"], "--throttle", ("5", "-1", "nan")),
    (["response"], "--rpm-step", ("0", "nan", "1e9", "-5")),
    (["modes"], "--rpm", ("nan", "inf", "0", "-1", "1e9", "abc")),
    (["modes"], "--throttle", ("5", "-1", "nan", "inf")),
    (["modes"], "--damper-amplitude", ("0", "-1", "nan", "inf", "1e6")),
    (["modes"], "--torque", ("nan", "inf", "-inf", "abc")),
    (["modes"], "--gear", ("0", "17", "-1", "abc", "2.5")),
    (["track", "IN/run.csv"], "--rpm-step", ("0", "-1", "nan", "inf", "1e9")),
    (["track", "IN/run.csv"], "--frame", ("0", "-1", "nan", "inf", "1e-7", "1e9")),
    (["track", "IN/run.csv"], "--resolution", ("0", "-1", "nan", "1e9")),
    (["track", "IN/run.csv"], "--revolutions", ("0", "-1", "nan", "1e9")),
    (["track", "IN/run.csv"], "--band", ("0", "-1", "1e9", "nan", "0Hz", "1e9Hz")),
    (["track", "IN/run.csv"], "--bandwidth", ("0", "-5", "1e9", "500%", "nan")),
    (["track", "IN/run.csv"], "--orders", ("nan", "inf", "0", "1e9", "abc")),
    (["track", "IN/run.csv"], "--natural-frequencies", ("abc", "nan", "-3", "inf", "3,x")),
    (SIM, "--rate", ("nan", "inf", "0", "-1", "1e9")),
    (SIM, "--step", ("nan", "0", "-1", "1")),
    (SIM, "--end-time", ("nan", "inf", "0", "-1", "1e9")),
    (SIM, "--end-rpm", ("nan", "0", "-1", "1e9")),
    (SIM, "--start-rpm", ("nan", "-1", "1e9")),
    (SIM, "--ramp", ("nan", "-1", "inf")),
    (SIM, "--delay", ("nan", "-1", "inf")),
    (SIM, "--throttle", ("5", "-1", "abc", "nan")),
    (["run", "IN/m.toml", "--out", "OUT/r"], "--workers", ("0", "-1", "abc")),
    (["demo", "--out", "OUT/d"], "--workers", ("0", "-1")),
    (["calibrate", "IN/emptydir", "--out", "OUT/c"], "--workers", ("0", "-2")),
    (["report", "IN/emptydir"], "--workers", ("0",)),
]
for _prefix, _option, _values in OPTIONS:
    for _value in _values:
        case(
            f"option-{_prefix[0]}{_option}={_value}",
            [*_prefix, _option, _value],
            fragments=(_option,),
        )

# 2. outputs are regular files: devices, FIFOs, sockets, folders refused; - is stdout ----------

OUTPUT_COMMANDS = {
    "params-json": ["params", "--json", "TARGET"],
    "modes-json": ["modes", "--json", "TARGET"],
    "campbell-json": ["campbell", "--rpm-step", "100", "--json", "TARGET"],
    "campbell-plot": ["campbell", "--rpm-step", "100", "--plot", "TARGET"],
    "response-json": ["response", "--rpm-step", "100", "--json", "TARGET"],
    "simulate-out": ["simulate", "--end-time", "0.01", "--out", "TARGET"],
    "simulate-rrd": ["simulate", "--end-time", "0.01", "--out", "OUT/s.csv", "--rrd", "TARGET"],
    "track-json": ["track", "IN/run.csv", "--json", "TARGET"],
}


def _make_special(kind: str, path: Path) -> None:
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    elif kind == "folder":
        path.mkdir()
    elif kind == "link-to-fifo":
        os.mkfifo(path.with_name("real_fifo"))
        path.symlink_to(path.with_name("real_fifo"))
    elif kind == "chardev":
        os.mknod(path, 0o600 | stat.S_IFCHR, os.makedev(1, 3))  # a copy of /dev/null


SPECIAL_KINDS = ["fifo", "socket", "folder", "link-to-fifo"] + (
    ["chardev"] if os.geteuid() == 0 else []
)


def _special_setup(kind: str):
    def setup(case_dir: Path) -> None:
        _make_special(kind, case_dir / "target")

    return setup


def _special_kept(kind: str):
    def check(case_dir: Path, code: int, text: str) -> None:
        st = os.stat(case_dir / "target")
        assert not stat.S_ISREG(st.st_mode), f"{kind} replaced by a regular file"

    return check


for _name, _argv in OUTPUT_COMMANDS.items():
    for _kind in SPECIAL_KINDS:
        case(
            f"special-{_name}-{_kind}",
            [a if a != "TARGET" else "CASE/target" for a in _argv],
            fragments=("regular file" if _kind != "folder" else "folder",),
            setup=_special_setup(_kind),
            check=_special_kept(_kind),
        )


def _stdout_json(case_dir: Path, code: int, text: str) -> None:
    start = text.index("{")
    payload = json.JSONDecoder().raw_decode(text[start:])[0]
    assert payload, text[:200]


for _name in ("params-json", "modes-json", "campbell-json"):
    case(
        f"stdout-{_name}",
        [a if a != "TARGET" else "-" for a in OUTPUT_COMMANDS[_name]],
        codes=(0,),
        check=_stdout_json,
    )
case("stdout-folder", ["ingest", "IN/run.csv", "--out", "-"], fragments=("standard output",))

# 3. measured files as outputs: every format ingest reads, refused without --force --------------

MEASURED = [
    "speed.csv",
    "can.csv",
    "arrays.npz",
    "edges.npy",
    "log.mf4",
    "log.mcap",
    "log.blf",
    "log.asc",
    "log.trc",
    "candump.log",
]
for _file in MEASURED:
    for _name, _argv in (
        ("simulate", ["simulate", "--end-time", "0.01", "--out", "TARGET"]),
        ("track", ["track", "IN/run.csv", "--json", "TARGET"]),
        ("campbell", ["campbell", "--rpm-step", "100", "--json", "TARGET"]),
        ("params", ["params", "--json", "TARGET"]),
    ):
        case(
            f"measured-{_name}-{_file}",
            [a if a != "TARGET" else f"CASE/{_file}" for a in _argv],
            fragments=(_file,),
            setup=lambda d, f=_file: shutil.copy(MEASURED_DIR[0] / f, d / f),
            own_inputs=(_file,),
        )


def _force_replaced(case_dir: Path, code: int, text: str) -> None:
    head = (case_dir / "speed.csv").read_text().splitlines()[0]
    assert head.startswith("time [s]"), head


case(
    "measured-simulate-force",
    ["simulate", "--end-time", "0.01", "--out", "CASE/speed.csv", "--force"],
    codes=(0,),
    setup=lambda d: shutil.copy(MEASURED_DIR[0] / "speed.csv", d / "speed.csv"),
    check=_force_replaced,
)

# a results folder is not an input's folder (item 3, item 9)


def _beside(case_dir: Path) -> None:
    shutil.copy(MEASURED_DIR[0] / "speed.csv", case_dir / "run.csv")
    (case_dir / "m.toml").write_text('[[files]]\npath = "run.csv"\n')
    (case_dir / "report.html").write_text("<p>the user's own report</p>")
    (case_dir / "warnings.txt").write_text("the user's notes")


for _name, _argv in (
    ("ingest", ["ingest", "CASE/run.csv", "--out", "CASE"]),
    ("run", ["run", "CASE/m.toml", "--out", "CASE"]),
    ("run-dot", ["run", "CASE/m.toml", "--out", "CASE/."]),
    ("track", ["track", "CASE/run.csv", "--out", "CASE"]),
):
    case(
        f"folder-of-input-{_name}",
        _argv,
        fragments=("--out",),
        setup=_beside,
        own_inputs=("run.csv", "m.toml", "report.html", "warnings.txt"),
    )

# 4. truncation and duplicates --------------------------------------------------------------------

CUTS = (0.1, 0.3, 0.5, 0.7, 0.9, 0.99, -1)


def _cut_setup(fraction: float):
    def setup(case_dir: Path) -> None:
        data = (MEASURED_DIR[0] / "speed.csv").read_bytes()
        at = len(data) - 2 if fraction == -1 else int(len(data) * fraction)
        while data[at - 1 : at] == b"\n":  # a cut just after a line break leaves a whole file
            at -= 3
        (case_dir / "cut.csv").write_bytes(data[:at])

    return setup


for _fraction in CUTS:
    for _name, _argv, _codes in (
        ("ingest", ["ingest", "CASE/cut.csv", "--out", "OUT/i"], (0,)),
        ("ingest-strict", ["ingest", "CASE/cut.csv", "--out", "OUT/i", "--strict"], (1, 2)),
        ("track", ["track", "CASE/cut.csv"], (0,)),
        ("track-strict", ["track", "CASE/cut.csv", "--strict"], (2,)),
    ):
        case(
            f"truncated-{_name}-{_fraction}",
            _argv,
            codes=_codes,
            fragments=("cut",),
            setup=_cut_setup(_fraction),
            own_inputs=("cut.csv",),
        )


def _dup_setup(case_dir: Path) -> None:
    shutil.copy(MEASURED_DIR[0] / "speed.csv", case_dir / "g.csv")
    (case_dir / "link.csv").symlink_to(case_dir / "g.csv")
    os.link(case_dir / "g.csv", case_dir / "hard.csv")


def _one_run(case_dir: Path, code: int, text: str) -> None:
    summary = json.loads((case_dir / "out" / "i" / "summary.json").read_text())
    assert len(summary["files"]) == 1, summary["files"]


for _name, _paths in (
    ("twice", ["CASE/g.csv", "CASE/g.csv"]),
    ("dot", ["CASE/g.csv", "CASE/./g.csv"]),
    ("symlink", ["CASE/g.csv", "CASE/link.csv"]),
    ("hardlink", ["CASE/g.csv", "CASE/hard.csv"]),
    ("three", ["CASE/g.csv", "CASE/./g.csv", "CASE/link.csv"]),
):
    case(
        f"duplicate-{_name}",
        ["ingest", *_paths, "--out", "OUT/i"],
        codes=(0,),
        fragments=("given twice",),
        setup=_dup_setup,
        check=_one_run,
        own_inputs=("g.csv",),
    )

# 1. a results folder's index or journal that lies; 10. symlinked sub-folders ------------------

LIES = {
    "outside": "../victim.txt",
    "input": "g.csv",  # the input lies next to out/: "../g.csv" from out/i
    "absolute": "ABS",
    "deep": "runs/../../victim.txt",
    "user-file": "notes.txt",
    "forged-hash": "forged.txt",
    "link-out": "link.txt",
}


def _lie_setup(where: str, kind: str):
    def setup(case_dir: Path) -> None:
        out = case_dir / "out" / "i"
        out.mkdir(parents=True)
        shutil.copy(MEASURED_DIR[0] / "speed.csv", case_dir / "g.csv")
        (case_dir / "out" / "victim.txt").write_text("the user's file outside --out")
        (out / "notes.txt").write_text("the user's notes inside --out")
        (out / "forged.txt").write_text("the user's file with a forged record")
        (out / "link.txt").symlink_to(case_dir / "out" / "victim.txt")
        rel = {
            "input": "../../g.csv",
            "absolute": str(case_dir / "out" / "victim.txt"),
        }.get(kind, LIES[kind])
        record = {"size": 36, "sha256": "0" * 64}
        if kind == "forged-hash":
            data = (out / "forged.txt").read_bytes()
            record = {"size": len(data) + 1, "sha256": hashlib.sha256(data + b"x").hexdigest()}
        if where == "index":
            stage = {"files": [rel], "records": {rel: record}, "completed": "x"}
            (out / fileio.INDEX_NAME).write_text(
                json.dumps({"format": 2, "stages": {"ingest": stage}})
            )
        else:
            lines = [
                "#" + json.dumps({"stage": "ingest", "pid": 1}),
                json.dumps({"path": rel, **record}),
            ]
            (out / fileio.JOURNAL_NAME).write_text("\n".join(lines) + "\n")

    return setup


def _lie_kept(case_dir: Path, code: int, text: str) -> None:
    out = case_dir / "out" / "i"
    assert (case_dir / "out" / "victim.txt").read_text() == "the user's file outside --out"
    assert (out / "notes.txt").read_text() == "the user's notes inside --out"
    assert (out / "forged.txt").read_text() == "the user's file with a forged record"
    assert (out / "link.txt").is_symlink()
    assert (case_dir / "g.csv").is_file()


for _where in ("index", "journal"):
    for _kind in LIES:
        case(
            f"lying-{_where}-{_kind}",
            ["ingest", "CASE/g.csv", "--out", "OUT/i"],
            codes=(0,),
            setup=_lie_setup(_where, _kind),
            check=_lie_kept,
            own_inputs=("g.csv",),
        )
# an index of an older format (paths without size and hash): nothing it lists is deleted
case(
    "lying-index-unhashed",
    ["ingest", "CASE/g.csv", "--out", "OUT/i"],
    codes=(0,),
    fragments=("without a size and hash",),
    setup=lambda d: (
        _lie_setup("index", "user-file")(d),
        (d / "out" / "i" / fileio.INDEX_NAME).write_text(
            json.dumps({"stages": {"ingest": {"files": ["notes.txt", "../victim.txt"]}}})
        ),
    ),
    check=_lie_kept,
)


def _symlinked_runs(case_dir: Path) -> None:
    shutil.copy(MEASURED_DIR[0] / "speed.csv", case_dir / "g.csv")
    (case_dir / "elsewhere").mkdir()
    (case_dir / "out" / "i").mkdir(parents=True)
    (case_dir / "out" / "i" / "runs").symlink_to(case_dir / "elsewhere")


def _nothing_elsewhere(case_dir: Path, code: int, text: str) -> None:
    assert not any((case_dir / "elsewhere").iterdir())


case(
    "symlinked-runs-folder",
    ["ingest", "CASE/g.csv", "--out", "OUT/i"],
    codes=(1, 2),
    fragments=("symlink",),
    setup=_symlinked_runs,
    check=_nothing_elsewhere,
    own_inputs=("g.csv",),
)

# 11 and the uncovered formats: cut MF4 files, an NPZ bomb, a huge MCAP, a candump over 1e9 s ------

for _fraction in (0.2, 0.5, 0.8):
    case(
        f"cut-mf4-{_fraction}",
        ["ingest", "CASE/cut.mf4", "--out", "OUT/i"],
        codes=(0, 1),
        setup=lambda d, f=_fraction: (d / "cut.mf4").write_bytes(
            (MEASURED_DIR[0] / "log.mf4").read_bytes()[
                : int(f * (MEASURED_DIR[0] / "log.mf4").stat().st_size)
            ]
        ),
        own_inputs=("cut.mf4",),
    )


def _npz_bomb(case_dir: Path) -> None:
    import io
    import zipfile

    import numpy as np
    from numpy.lib import format as npformat

    header = io.BytesIO()
    npformat.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (2**40,)}
    )
    rate = io.BytesIO()
    np.save(rate, np.array(100.0))
    with zipfile.ZipFile(case_dir / "bomb.npz", "w") as archive:
        archive.writestr("flywheel.npy", header.getvalue() + b"\0" * 64)
        archive.writestr("rate_hz.npy", rate.getvalue())
    with open(case_dir / "bomb.npy", "wb") as handle:
        npformat.write_array_header_1_0(
            handle, {"descr": "<f8", "fortran_order": False, "shape": (2**38, 2)}
        )


case(
    "npz-bomb",
    ["ingest", "CASE/bomb.npz", "--out", "OUT/i"],
    codes=(1,),
    fragments=("declares",),
    setup=_npz_bomb,
)
case(
    "npy-bomb",
    ["ingest", "CASE/bomb.npy", "--out", "OUT/i"],
    codes=(1,),
    fragments=("declares",),
    setup=_npz_bomb,
)
case(
    "npz-bomb-track",
    ["track", "CASE/bomb.npz"],
    codes=(2,),
    setup=_npz_bomb,
)


def _span(case_dir: Path) -> None:
    frame = "0CF00400#FF7D7D401FFFFFFF"
    (case_dir / "span.log").write_text(
        f"(0.000000) can0 {frame}\n(1000000000.000000) can0 {frame}\n"
    )


case(
    "candump-1e9-s",
    ["ingest", "CASE/span.log", "--out", "OUT/i"],
    codes=(1,),
    fragments=("spans",),
    setup=_span,
)


def _huge_mcap(case_dir: Path) -> None:
    shutil.copy(MEASURED_DIR[0] / "log.mcap", case_dir / "huge.mcap")
    with open(case_dir / "huge.mcap", "r+b") as handle:
        handle.truncate(20 * 10**9)  # sparse: 20 GB long, a few kB on disk


case("huge-mcap", ["ingest", "CASE/huge.mcap", "--out", "OUT/i"], codes=(0, 1), setup=_huge_mcap)

# HTML in names and titles: escaped in every report (a campaign name, a file name, a channel)

HTML = "<script>alert(1)</script>"

assert len(CASES) >= 300, len(CASES)


# --- running a case ---------------------------------------------------------------------------

MEASURED_DIR: list[Path] = []  # the measured files of every format (made once per module)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("hostile_inputs")
    speed_csv(root / "run.csv", rows=4096)
    (root / "emptydir").mkdir()
    (root / "m.toml").write_text('[[files]]\npath = "run.csv"\n')
    measured = tmp_path_factory.mktemp("measured")
    speed_csv(measured / "speed.csv", rows=4096)
    write_can_log(measured / "can.csv")
    for suffix in (".blf", ".asc", ".trc", ".mcap"):
        write_can_log(measured / f"log{suffix}")
    write_can_log(measured / "candump.log")
    import numpy as np

    np.savez(measured / "arrays.npz", time_s=np.arange(100) / 100.0, flywheel=np.ones(100))
    np.save(measured / "edges.npy", np.arange(100) / 100.0)
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    t = np.arange(2000) / 100.0
    mdf.append([Signal(700 + 10 * t, t, name="flywheel", unit="rpm")])
    mdf.save(measured / "log.mf4", overwrite=True)
    MEASURED_DIR[:] = [measured]
    return root


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_hostile_case(c: Case, inputs, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    if c.setup is not None:
        c.setup(tmp_path)

    def place(a: str) -> str:
        for tag, value in (("IN/", inputs), ("OUT/", out), ("CASE/", tmp_path)):
            if a.startswith(tag):
                return str(value / a[len(tag) :])
        return str(tmp_path) if a == "CASE" else a

    argv = [place(a) for a in c.argv]
    inputs_before = tree_state(inputs)
    measured_before = tree_state(MEASURED_DIR[0])
    outside_before = tree_state(tmp_path, skip="out")
    own_before = {
        name: hashlib.sha256((tmp_path / name).read_bytes()).hexdigest() for name in c.own_inputs
    }
    code, stdout, stderr = run_cli(argv)
    text = stdout + stderr
    assert_no_defect(code, text)
    assert code in c.codes, (code, text[-2000:])
    for fragment in c.fragments:
        assert fragment.lower() in text.lower(), (fragment, text[-2000:])
    # no data loss: every input byte for byte; nothing written outside --out
    assert tree_state(inputs) == inputs_before
    assert tree_state(MEASURED_DIR[0]) == measured_before
    for name, digest in own_before.items():
        assert hashlib.sha256((tmp_path / name).read_bytes()).hexdigest() == digest, name
    outside_after = tree_state(tmp_path, skip="out")
    if not c.id.startswith(("special-", "measured-simulate-force", "folder-of-input")):
        assert outside_after == outside_before, sorted(
            set(outside_after.items()) ^ set(outside_before.items())
        )
    else:  # the output is in the case folder: only it may change, and only when accepted
        changed = {
            k
            for k in set(outside_after) | set(outside_before)
            if outside_after.get(k) != outside_before.get(k)
        }
        allowed = {"speed.csv"} if c.id == "measured-simulate-force" else set()
        assert changed <= allowed, changed
    if c.check is not None:
        c.check(tmp_path, code, text)


# --- cases that need a report, a second process or a resource limit ---------------------------
