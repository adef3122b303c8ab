"""The layer contract of docs/architecture.md, checked on the source tree.

Layers, top to bottom: ``torsion.cli`` > ``torsion.workflow`` > ``torsion.sample_data`` >
``torsion.reports`` > ``torsion.calib`` > (``torsion.ingest`` | ``torsion.model``) > the shared
modules (``torsion.vocabulary``, ``torsion.fileio``, ``torsion.errors``). A module may import its
own layer and any layer below it; ``ingest`` and ``model`` never import each other. Every import
counts, also the lazy ones inside functions and the ones named in a string:
``importlib.import_module("torsion.…")`` and ``__import__("torsion.…")`` are read like import
statements (a relative name against its ``package`` argument); an f-string that begins with the
module's own ``__name__`` or ``__package__`` stays in its package; any other computed name makes
every ``torsion.…`` string of that module count as imported (the checker over-approximates rather
than miss one). import-linter checks the same contract on a regular install
(``test_import_linter_contract``, ``.importlinter``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# folder in the repository -> installed package
FOLDERS = {
    "torsion/cli": "torsion.cli",
    "torsion/workflow": "torsion.workflow",
    "sample_data": "torsion.sample_data",
    "reports": "torsion.reports",
    "calib": "torsion.calib",
    "ingest": "torsion.ingest",
    "model": "torsion.model",
}
SHARED = ("torsion.vocabulary", "torsion.fileio", "torsion.errors", "torsion.progress", "torsion")
RANK = {
    "torsion.cli": 6,
    "torsion.workflow": 5,
    "torsion.sample_data": 4,
    "torsion.reports": 3,
    "torsion.calib": 2,
    "torsion.ingest": 1,
    "torsion.model": 1,
}
for _name in SHARED:
    RANK[_name] = 0
INDEPENDENT = {("torsion.ingest", "torsion.model"), ("torsion.model", "torsion.ingest")}


def layer_of(module: str) -> str | None:
    """The layer a dotted ``torsion.…`` module belongs to (the longest matching prefix)."""
    best = None
    for name in RANK:
        if (module == name or module.startswith(name + ".")) and (
            best is None or len(name) > len(best)
        ):
            best = name
    return best


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT)
    for folder, package in sorted(FOLDERS.items(), key=lambda kv: -len(kv[0])):
        if rel.as_posix().startswith(folder + "/"):
            inner = rel.relative_to(folder).with_suffix("")
            parts = [p for p in inner.parts if p != "__init__"]
            return ".".join([package, *parts])
    parts = [p for p in rel.with_suffix("").parts if p != "__init__"]
    return ".".join(parts)


def _is_import_call(node: ast.AST) -> bool:
    """``importlib.import_module(…)``, ``import_module(…)`` or ``__import__(…)``."""
    if not isinstance(node, ast.Call) or not node.args:
        return False
    func = node.func
    if isinstance(func, ast.Name):
        return func.id in ("import_module", "__import__")
    return isinstance(func, ast.Attribute) and func.attr == "import_module"


def _resolve(name: str, package: str) -> str:
    """A name as ``importlib.import_module(name, package)`` resolves it."""
    level = len(name) - len(name.lstrip("."))
    if not level:
        return name
    base = package.split(".")
    base = base[: len(base) - (level - 1)]
    rest = name[level:]
    return ".".join([*base, rest] if rest else base)


def _string_imports(tree: ast.AST, package: str) -> list[tuple[int, str]]:
    """The modules named by the import calls of ``tree`` (see the module notes)."""
    out: list[tuple[int, str]] = []
    computed: list[int] = []
    for node in ast.walk(tree):
        if not _is_import_call(node):
            continue
        arg = node.args[0]
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            out.append((node.lineno, _resolve(arg.value, package)))
        elif (
            isinstance(arg, ast.JoinedStr)
            and arg.values
            and isinstance(arg.values[0], ast.FormattedValue)
            and isinstance(arg.values[0].value, ast.Name)
            and arg.values[0].value.id in ("__name__", "__package__")
        ):
            continue  # f"{__name__}.{sub}": a module of its own package
        else:
            computed.append(node.lineno)
    if computed:  # a computed name: every torsion.… string of the module may be it
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                text = node.value
                if (text == "torsion" or text.startswith("torsion.")) and text.replace(
                    ".", ""
                ).replace("_", "").isalnum():
                    out.append((node.lineno, text))
    return out


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """Every ``torsion.…`` module ``source`` imports (absolute or relative, in a statement or in
    an import call's string), with its line."""
    out = []
    package = module if is_package else module.rpartition(".")[0]
    tree = ast.parse(source)
    out += _string_imports(tree, package)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            out.append((node.lineno, target))
            out += [(node.lineno, f"{target}.{a.name}") for a in node.names]
    return [(line, name) for line, name in out if name == "torsion" or name.startswith("torsion.")]


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    here = layer_of(module)
    if here is None:
        return []
    found = []
    for line, target in imported_modules(source, module, is_package):
        there = layer_of(target)
        if there is None or there == here:
            continue
        if RANK[there] > RANK[here] or (here, there) in INDEPENDENT:
            found.append(f"{module}:{line} imports {target} ({here} may not import {there})")
    return sorted(set(found))


def source_files():
    for folder in FOLDERS:
        yield from sorted((ROOT / folder).rglob("*.py"))
    yield from sorted((ROOT / "torsion").glob("*.py"))


def test_no_module_imports_upward():
    problems = []
    files = list(source_files())
    assert len(files) > 50  # the tree was found
    for path in files:
        problems += violations(
            path.read_text(encoding="utf-8"), module_name(path), path.name == "__init__.py"
        )
    assert not problems, "layer contract broken:\n" + "\n".join(problems)


def test_no_module_imports_a_bare_folder_name():
    # `from ingest.types import …` works from the repository root only; installed it is
    # `torsion.ingest.types` (a fixer that derives names from folders writes the bare form)
    bare = ("model", "ingest", "calib", "reports", "sample_data")
    problems = []
    for path in source_files():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            problems += [
                f"{path.relative_to(ROOT)}:{node.lineno}: {n}"
                for n in names
                if n.split(".")[0] in bare
            ]
    assert not problems, "bare package names:\n" + "\n".join(problems)


@pytest.mark.parametrize(
    ("module", "source"),
    [
        ("torsion.model.linear", "from torsion.ingest.tracking import track_run\n"),
        ("torsion.ingest.runs", "def f():\n    import torsion.model.params\n"),
        ("torsion.calib.predict", "from torsion.reports.figures import draw\n"),
        ("torsion.reports.html", "from torsion.workflow import demo\n"),
        ("torsion.workflow.demo", "from torsion.cli.model import add_model_options\n"),
        ("torsion.ingest.tracking.track", "from ...cli import main\n"),
        ("torsion.vocabulary", "from torsion.model.params import load_parameters\n"),
        # imports named in strings (deploy.py once warmed the kernels so)
        ("torsion.deploy", 'import importlib\nimportlib.import_module("torsion.ingest.speed")\n'),
        ("torsion.ingest.runs", 'def f():\n    return __import__("torsion.model.params")\n'),
        (
            "torsion.model.linear",
            'from importlib import import_module\nimport_module("torsion.ingest.tracking.vkf")\n',
        ),
        ("torsion.calib.targets", 'importlib.import_module("..reports.figures", __package__)\n'),
        (
            "torsion.model.x",
            'NAMES = ("torsion.calib.targets",)\nfor n in NAMES:\n    importlib.import_module(n)\n',
        ),
    ],
)
def test_the_contract_fails_on_an_upward_import(module, source):
    # the checker itself: each of these breaks the contract and must be reported
    assert violations(source, module), f"{module}: an upward import went unnoticed"


def test_allowed_imports_pass():
    assert not violations("from torsion.model.params import load_parameters\n", "torsion.calib.x")
    assert not violations("from torsion.vocabulary import PLACES\n", "torsion.ingest.runs")
    assert not violations("from .tracking import track_run\n", "torsion.ingest.runs")
    assert not violations("from torsion.workflow.demo import cmd_demo\n", "torsion.cli.demo")
    # the lazy exports of a package: a module of its own package, named from __name__
    lazy = 'importlib.import_module(f"{__name__}.{module}")\n'
    assert not violations(lazy, "torsion.ingest.tracking", is_package=True)
    assert not violations('importlib.import_module("torsion.ingest.speed")\n', "torsion.calib.x")


def test_the_string_imports_are_read():
    # the reader itself, on the forms it resolves (a number-free truth: the names written)
    source = (
        "import importlib\n"
        'importlib.import_module("torsion.model.params")\n'
        '__import__("torsion.ingest.runs")\n'
        'importlib.import_module(".vkf", __package__)\n'
    )
    found = [name for _, name in imported_modules(source, "torsion.ingest.tracking.x", False)]
    assert found == ["torsion.model.params", "torsion.ingest.runs", "torsion.ingest.tracking.vkf"]


def test_every_package_folder_is_installed():
    # pyproject.toml lists the installed packages explicitly (package-dir mapping): every folder
    # with an __init__.py under a mapped folder must be in that list, or a wheel misses it
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    mapping = config["tool"]["setuptools"]["package-dir"]
    found = set()
    for package, folder in mapping.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            inner = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join([package, *inner]))
    assert found == listed, (
        f"not installed: {sorted(found - listed)}; gone: {sorted(listed - found)}"
    )


def test_the_bare_folders_are_not_importable():
    # the namespace is the only way in: no top-level model, ingest, calib or reports
    import importlib.util

    for name in ("model", "ingest", "calib", "reports", "sample_data"):
        assert importlib.util.find_spec(name) is None, name


def _pip(args: list[str]):
    """``pip ARGS`` of this interpreter; the ``build/`` folder setuptools leaves in the tree is
    removed again when the run made it."""
    import shutil
    import subprocess
    import sys

    leftover = not (ROOT / "build").exists()
    try:
        return subprocess.run(
            [sys.executable, "-m", "pip", *args], capture_output=True, text=True, timeout=600
        )
    finally:
        if leftover:
            shutil.rmtree(ROOT / "build", ignore_errors=True)


@pytest.mark.slow
def test_the_wheel_carries_the_namespace_and_the_sample_campaign(tmp_path):
    # a regular (not editable) install must hold everything under torsion/, the sample
    # campaign as package data included, and no generic top-level package
    import zipfile

    build = _pip(["wheel", str(ROOT), "--no-deps", "-q", "-w", str(tmp_path)])
    # a failed build is a failure: the wheel is what a user installs (issue 25, #13)
    assert build.returncode == 0, f"cannot build the wheel: {build.stderr.strip()[-600:]}"
    (wheel,) = tmp_path.glob("*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"torsion"}, tops
    for needed in (
        "torsion/sample_data/manifest.toml",
        "torsion/sample_data/truth.toml",
        "torsion/sample_data/logs/g10_full_wot.mcap",
        "torsion/model/presets/heavy_truck_6x4.toml",
        "torsion/ingest/data/j1939_workbench.dbc",
        "torsion/reports/templates/report.html.j2",
        "torsion/workflow/campaign.py",
        "torsion/cli/main.py",
    ):
        assert needed in names, needed


@pytest.mark.slow
def test_import_linter_contract(tmp_path):
    # the same contract for a standard checker (importlinter.ini beside this file), on a regular
    # install: import-linter walks an installed package's folders, and only an install puts
    # ingest/, model/, calib/ … under torsion/ (package-dir). It reads import statements only;
    # the strings of import calls are this file's checker's (above). Then an upward import
    # written into the install must break it.
    import importlib.util
    import os
    import subprocess
    import sys

    if importlib.util.find_spec("importlinter") is None:
        pytest.skip("import-linter is not installed (pip install import-linter; test-only)")
    site = tmp_path / "site"
    install = _pip(["install", "-q", "--no-deps", "--target", str(site), str(ROOT)])
    if install.returncode != 0:
        pytest.skip(f"cannot install the package here: {install.stderr.strip()[-300:]}")
    config = ROOT / "tests" / "architecture" / "importlinter.ini"
    lint = [sys.executable, "-c", "from importlinter.cli import lint_imports_command as c; c()"]

    def run():
        env = {**os.environ, "PYTHONPATH": str(site)}
        return subprocess.run(
            [*lint, str(config)], capture_output=True, text=True, cwd=tmp_path, env=env
        )

    kept = run()
    assert kept.returncode == 0, kept.stdout[-2000:] + kept.stderr[-2000:]
    assert "1 kept, 0 broken" in kept.stdout
    # the checker saw the installed tree, every package of it
    assert f"Analyzed {len(list((site / 'torsion').rglob('*.py')))} files" in kept.stdout
    vocabulary = site / "torsion" / "vocabulary.py"
    vocabulary.write_text(
        vocabulary.read_text(encoding="utf-8") + "\nfrom torsion.model import params\n",
        encoding="utf-8",
    )
    broken = run()
    assert broken.returncode != 0 and "BROKEN" in broken.stdout, broken.stdout[-2000:]
    assert "torsion.vocabulary -> torsion.model.params" in broken.stdout
