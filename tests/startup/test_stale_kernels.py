"""Cached kernels older than their sources are dropped (torsion.deploy.drop_stale_kernels).

numba checks only the source file of the function it caches; the simulation kernel inlines the
element and engine functions of other files, so an edit or upgrade of those alone would keep
loading the old machine code. The truth here: the fingerprint is the sha256 of the sources'
names and bytes, computed independently below; files of other modules are never touched."""

import hashlib

from torsion import deploy


def test_sources_cover_every_cached_kernel_module():
    names = {p.name for p in deploy.kernel_sources()}
    for module in ("nonlinear_kernel.py", "shaft.py", "mesh.py", "damper.py", "kernel.py"):
        assert module in names
    assert {"speed.py", "vkf.py", "dsp.py"} <= names


def test_fingerprint_is_the_sources_hash():
    sources = deploy.kernel_sources()
    digest = hashlib.sha256()
    for path in sources:
        digest.update(path.name.encode() + path.read_bytes())
    assert deploy.kernel_fingerprint(sources) == digest.hexdigest()


def test_stale_cache_dropped_once_other_modules_kept(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    folder = tmp_path / "elements_1a2b"
    folder.mkdir()
    ours = [folder / "shaft.evaluate-40.py311.nbi", folder / "shaft.evaluate-40.py311.1.nbc"]
    theirs = folder / "unrelated.work-3.py311.nbi"
    for f in [*ours, theirs]:
        f.write_bytes(b"x")
    (tmp_path / deploy.STAMP_NAME).write_text("an older fingerprint\n")
    assert deploy.drop_stale_kernels() == 2
    assert not any(f.exists() for f in ours) and theirs.exists()
    stamp = (tmp_path / deploy.STAMP_NAME).read_text().strip()
    assert stamp == deploy.kernel_fingerprint()
    # the sources unchanged since: the cache (made again meanwhile) stays
    for f in ours:
        f.write_bytes(b"x")
    assert deploy.drop_stale_kernels() == 0
    assert all(f.exists() for f in ours)


def test_unchanged_sources_are_not_read_again_and_an_edit_is_seen(tmp_path, monkeypatch):
    """A start-up whose sources have the signature (path, size, mtime) of the last check reads
    none of them; an edited source (a new size and time) is hashed and its kernels dropped."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    source = tmp_path / "src" / "shaft.py"
    source.parent.mkdir()
    source.write_text("STIFFNESS = 1.0\n")
    monkeypatch.setattr(deploy, "kernel_sources", lambda: [source])
    cached = tmp_path / "cache" / "elements" / "shaft.evaluate-40.py311.nbi"
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"x")
    assert deploy.drop_stale_kernels() == 1  # no stamp yet: a new cache
    cached.write_bytes(b"x")
    stamp = tmp_path / "cache" / deploy.STAMP_NAME
    expected = hashlib.sha256(b"shaft.py" + source.read_bytes()).hexdigest()
    assert stamp.read_text().strip() == expected

    hashed = []
    real = deploy.kernel_fingerprint
    monkeypatch.setattr(deploy, "kernel_fingerprint", lambda s=None: hashed.append(1) or real(s))
    assert deploy.drop_stale_kernels() == 0 and cached.exists()
    assert hashed == []  # the signature matched: nothing read or hashed
    source.write_text("STIFFNESS = 2.0  # edited\n")
    assert deploy.drop_stale_kernels() == 1 and not cached.exists()
    assert hashed == [1]
    assert stamp.read_text().strip() == real([source])
