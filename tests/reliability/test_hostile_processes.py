"""Issue 25 acceptance, the cases that need more than one call: HTML in names and titles, full
and read-only disks (``prlimit --fsize``), two commands into one folder at once, and kills of
``torsion run``, ``simulate``, the pool workers and the kernel warm-up (the children die with the
command). The generated corpus of single calls is ``test_hostile_corpus.py``."""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .helpers import SAMPLE, run_cli, speed_csv
from .test_hostile_corpus import HTML, assert_no_defect


def test_html_in_names_and_titles_is_escaped_in_the_report(tmp_path, monkeypatch):
    # a campaign name, a file name and a channel name that carry markup: the report shows them
    # as text (every vector escaped), and runs no script
    monkeypatch.chdir(tmp_path)
    run = speed_csv(tmp_path / "run.csv", rows=8192)
    lines = run.read_text().splitlines()
    lines[0] = f"time [s],flywheel [rpm],gearbox_input [rpm],{HTML} [rpm]"
    lines[1:] = [f"{line},{line.split(',')[1]}" for line in lines[1:]]
    named = tmp_path / "<img src=x onerror=alert(2)>.csv"
    named.write_text("\n".join(lines) + "\n")
    manifest = tmp_path / "m.toml"
    manifest.write_text(
        f'[campaign]\nname = "{HTML}"\n[[files]]\npath = "{named.name}"\ngear = 10\n'
        'load = "full"\nthrottle = "wot"\n'
    )
    results = tmp_path / "results"
    code, _, err = run_cli(["ingest", manifest, "--out", results / "ingest", "--quiet"])
    assert_no_defect(code, err)
    assert code == 0, err
    code, _, err = run_cli(["report", results, "--html", tmp_path / "r.html", "--quiet"])
    assert_no_defect(code, err)
    assert code == 0, err
    page = (tmp_path / "r.html").read_text()
    for vector in (HTML, "<img src=x onerror=alert(2)>"):
        assert vector not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page  # shown, as text
    assert page.count("<script") == page.count("</script>")  # only the page's own scripts


def _subprocess(*args, **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run(
        [sys.executable, "-m", "torsion.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        **kwargs,
    )


@pytest.mark.skipif(shutil.which("prlimit") is None, reason="prlimit (util-linux) missing")
@pytest.mark.parametrize(
    "argv",
    [
        ["params", "--json", "OUT/p.json"],
        ["campbell", "--rpm-step", "10", "--json", "OUT/p.json"],
        ["ingest", "RUN", "--out", "OUT"],
    ],
    ids=["params", "campbell", "ingest"],
)
def test_a_full_disk_fails_cleanly_and_keeps_the_earlier_output(tmp_path, argv):
    # RLIMIT_FSIZE: a write past 4 kB fails (EFBIG, Python ignores SIGXFSZ) as on a full disk
    out = tmp_path / "out"
    out.mkdir()
    earlier = b'{"the earlier": "output"}\n'
    (out / "p.json").write_bytes(earlier)
    run = speed_csv(tmp_path / "run.csv", rows=4096)
    argv = [str(out / a[4:]) if a.startswith("OUT/") else a for a in argv]
    argv = [str(out) if a == "OUT" else str(run) if a == "RUN" else a for a in argv]
    before = hashlib.sha256(run.read_bytes()).hexdigest()
    done = subprocess.run(
        ["prlimit", "--fsize=4096", sys.executable, "-m", "torsion.cli.main", *argv],
        capture_output=True,
        text=True,
    )
    assert_no_defect(done.returncode, done.stderr)
    assert done.returncode != 0, done.stderr
    assert "error" in done.stderr.lower() or "failed" in done.stdout.lower()
    assert (out / "p.json").read_bytes() == earlier  # the earlier output is whole
    assert hashlib.sha256(run.read_bytes()).hexdigest() == before
    assert not list(out.rglob(".*.tmp")), list(out.rglob(".*.tmp"))


def test_two_commands_into_one_folder_at_once(tmp_path):
    # a second process holds the folder's stage; every stage command into it is refused
    out = tmp_path / "out"
    run = speed_csv(tmp_path / "run.csv", rows=4096)
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\nfrom torsion import fileio\n"
            f"with fileio.results_stage({str(out)!r}, 'ingest'):\n"
            "    print('held', flush=True)\n    time.sleep(60)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        for argv in (
            ["ingest", run, "--out", out],
            ["calibrate", SAMPLE, "--fidelity", "modal", "--out", out],
        ):
            code, _, err = run_cli(argv)
            assert_no_defect(code, err)
            assert code == 2, err
            assert "another torsion command is writing" in err
    finally:
        holder.kill()
        holder.wait()
    assert hashlib.sha256(run.read_bytes()).hexdigest()


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_no_child_outlives_a_killed_run(tmp_path):
    # torsion run starts the kernel warm-up and, calibrating, a pool: kill -9 it once children
    # exist; within a few seconds every child has ended (PR_SET_PDEATHSIG with the parent's pid)

    manifest = SAMPLE / "manifest.toml"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "torsion.cli.main",
            "run",
            manifest,
            "--out",
            tmp_path / "r",
            "--workers",
            "2",
            "--no-rrd",
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    children: set[int] = set()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None and not children:
        children = _children(process.pid)
        time.sleep(0.05)
    assert children, "torsion run started no child process"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if _alive(p)], "a child outlived its killed command"


@pytest.mark.slow
def test_kill_simulate_then_rerun_leaves_the_output_whole_and_no_temporaries(tmp_path):
    import random

    out = tmp_path / "s.csv"
    argv = ["simulate", "--end-time", "1.5", "--quiet", "--out", out, "--force"]
    first = _subprocess(*argv)
    assert first.returncode == 0, first.stderr
    reference = out.read_bytes()
    rng = random.Random(25)
    for _ in range(6):
        process = subprocess.Popen(
            [sys.executable, "-m", "torsion.cli.main", *map(str, argv)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(rng.uniform(0.3, 3.0))
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
        process.wait()
        assert out.read_bytes() == reference  # the earlier output, whole, or the same new one
    again = _subprocess(*argv)
    assert again.returncode == 0, again.stderr
    assert out.read_bytes() == reference
    assert not list(tmp_path.glob(".*.tmp")), list(tmp_path.glob(".*.tmp"))


def _kill_parent_and_watch_children(script: str, env: dict | None = None) -> set[int]:
    """Run ``script`` (it prints ``ready`` once its children run), kill -9 it, and return the
    children still alive 5 s later."""

    parent = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={**os.environ, **(env or {})},
    )
    assert parent.stdout.readline().strip() == "ready"
    children = _children(parent.pid)
    assert children, "the script started no child"
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.05)
    return {p for p in children if _alive(p)}


def test_pool_workers_die_with_a_killed_command():
    # the workers sleep a minute: only their parent's death can end them within 5 s
    script = (
        "import time\nfrom torsion.calib.executor import ProcessExecutor\n"
        "pool = ProcessExecutor(2)\nfutures = pool.submit(time.sleep, [(60,), (60,)])\n"
        "time.sleep(1.5)\nprint('ready', flush=True)\ntime.sleep(60)\n"
    )
    assert not _kill_parent_and_watch_children(script)


def test_the_kernel_warm_up_dies_with_a_killed_command(tmp_path):
    # an empty numba cache: the warm-up compiles for many seconds, unless its parent's death
    # ends it
    script = (
        "import time\nfrom torsion.workflow.warm import start_warm_kernels\n"
        "child = start_warm_kernels()\nassert child is not None\ntime.sleep(0.5)\n"
        "print('ready', flush=True)\ntime.sleep(60)\n"
    )
    left = _kill_parent_and_watch_children(script, {"NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert not left


@contextlib.contextmanager
def _small_disk(folder: Path, options: str):
    """A tmpfs at ``folder`` (``size=…``, ``ro``) when this process may mount one, else skip."""
    folder.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode(errors='replace')[:200]}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], capture_output=True)


def test_a_read_only_output_disk_fails_cleanly(tmp_path):
    if os.geteuid() != 0:  # a folder without write permission is read-only to its user
        disk = tmp_path / "ro"
        disk.mkdir()
        disk.chmod(0o555)
        context = contextlib.nullcontext(disk)
    else:  # root writes through permissions: a read-only file system
        context = _small_disk(tmp_path / "ro", "ro,size=1m")
    run = speed_csv(tmp_path / "run.csv", rows=4096)
    with context as disk:
        for argv in (
            ["params", "--json", disk / "p.json"],
            ["ingest", run, "--out", disk / "i"],
            ["track", run, "--json", disk / "t.json"],
        ):
            code, out, err = run_cli(argv)
            assert_no_defect(code, out + err)
            assert code == 2, (argv, out, err)
            assert str(disk) in err, err
        assert not list(disk.iterdir())


def test_a_full_output_disk_fails_cleanly_and_leaves_no_temporaries(tmp_path):
    run = speed_csv(tmp_path / "run.csv", rows=16384)
    before = hashlib.sha256(run.read_bytes()).hexdigest()
    with _small_disk(tmp_path / "full", "size=64k") as disk:
        (disk / "p.json").write_bytes(b"{}\n")
        for argv in (
            ["ingest", run, "--out", disk / "i"],
            ["campbell", "--rpm-step", "1", "--json", disk / "p.json"],
        ):
            code, out, err = run_cli(argv)
            assert_no_defect(code, out + err)
            assert code in (1, 2), (argv, out, err)
        assert (disk / "p.json").read_bytes() == b"{}\n"  # the earlier output is whole
        leftovers = [p for p in disk.rglob(".*.tmp")]
        assert not leftovers, leftovers
    assert hashlib.sha256(run.read_bytes()).hexdigest() == before


@pytest.mark.parametrize("name", ["ingest", "tracking", "calibration", "simulation", "report.html"])
def test_run_refuses_a_symlinked_stage_folder_of_its_results_folder(tmp_path, name):
    """Issue 25, item 10 for ``torsion run``: a stage folder (or the report) that is a symlink
    inside ``--out`` would take the stage's writes outside it; refused before any work, and
    nothing is written where it leads."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    victim = elsewhere / "keep.txt"
    victim.write_text("mine\n", encoding="utf-8")
    out = tmp_path / "out"
    out.mkdir()
    (out / name).symlink_to(elsewhere if "." not in name else victim)
    code, _out, err = run_cli(["run", SAMPLE / "manifest.toml", "--out", out, "--no-rrd"])
    assert code == 2, err
    assert "symlink inside the results folder" in err and name in err
    assert sorted(p.name for p in elsewhere.iterdir()) == ["keep.txt"]
    assert victim.read_text(encoding="utf-8") == "mine\n"
    assert_no_defect(code, err)
