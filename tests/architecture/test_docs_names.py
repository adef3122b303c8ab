"""docs/architecture.md names only modules, types and functions that exist.

Every backticked name on the page is read in its place: a table row, a bullet or a paragraph
(an "item"). Checked:

- a repository path (a name with ``/`` or ending in ``.py``): the file or folder exists (``<id>``
  and ``*`` match any text);
- a dotted ``torsion.*`` module name (or ``torsion``): it imports;
- a type (``CamelCase``, optionally ``.attribute``): in the "type" column of a table with a
  "defined in" column, the class is *defined* (``__module__``) in a module that row's "defined
  in" cell names; anywhere else, it is importable from a module the item names, or else from one
  the page names; the attribute exists;
- a lower-case identifier (``track_run``, ``_PROPS``) in an item that names a module: importable
  from one of the item's modules.

The failure says which name in which row or line is missing, so a module move that leaves the
page stale is found by name. The checker is tested on purpose-made stale text.
"""

from __future__ import annotations

import importlib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "architecture.md"

BACKTICKED = re.compile(r"`([^`\n]+)`")
TYPE = re.compile(r"^([A-Z][a-z0-9]+[A-Za-z0-9]*)(?:\.([A-Za-z_]\w*))?(?:\(.*\))?$")
IDENTIFIER = re.compile(r"^(_?[a-z_][a-z0-9_]*|_?[A-Z][A-Z0-9_]+)(?:\(.*\))?$")
MODULE_NAME = re.compile(r"^torsion(?:\.[a-z_][a-z0-9_]*)*$")
PATH = re.compile(r"^[\w.<>*\-/]+$")


@dataclass
class Item:
    """One table row, bullet or paragraph of the page, with what locates it in a message."""

    line: int
    where: str
    cells: list[str] = field(default_factory=list)  # table cells; [text] otherwise
    header: list[str] = field(default_factory=list)  # the table's header cells

    def names(self, cell: str | None = None) -> list[str]:
        texts = self.cells if cell is None else [cell]
        return [m for text in texts for m in BACKTICKED.findall(text)]


def package_dirs() -> dict[str, str]:
    """Top-level folder -> installed package (``ingest`` -> ``torsion.ingest``), from the
    ``package-dir`` mapping of pyproject.toml."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    mapping = config["tool"]["setuptools"]["package-dir"]
    return {folder: package for package, folder in mapping.items()}


def is_path(name: str) -> bool:
    return bool(PATH.match(name)) and ("/" in name or name.endswith(".py"))


def module_of(path: str, dirs: dict[str, str]) -> str | None:
    """The importable name of a repository path to a Python module (``None`` for folders,
    globs and other files)."""
    if not path.endswith(".py") or "<" in path or "*" in path:
        return None
    parts = path[: -len(".py")].split("/")
    if parts[0] not in dirs:
        return None
    parts = [*dirs[parts[0]].split("."), *parts[1:]]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def path_exists(path: str, root: Path) -> bool:
    pattern = re.sub(r"<[^>]*>", "*", path).rstrip("/")
    if "*" in pattern:
        return any(root.glob(pattern))
    return (root / pattern).exists()


def items(text: str) -> list[Item]:
    """The page's table rows, bullets and paragraphs, each with its line and place."""
    out: list[Item] = []
    section = "(top)"
    header: list[str] | None = None  # the header cells of the table being read
    paragraph: Item | None = None
    for number, line in enumerate(text.split("\n"), start=1):
        stripped = line.strip()
        if stripped.startswith("|"):
            paragraph = None
            cells = [c.strip() for c in stripped.strip("|").split("|")]
            if all(re.fullmatch(r":?-+:?", c) for c in cells):
                continue
            if header is None:
                header = cells
                out.append(Item(number, f"table under '{section}', header row", cells))
            else:
                row = f"table under '{section}', row '{cells[0][:60]}'"
                out.append(Item(number, row, cells, header))
            continue
        header = None
        if stripped.startswith("#"):
            section = stripped.lstrip("#").strip()
            paragraph = None
        elif not stripped or stripped.startswith("```"):
            paragraph = None
        elif stripped.startswith(("- ", "* ")) or paragraph is None:
            paragraph = Item(number, f"under '{section}'", [stripped])
            out.append(paragraph)
        else:
            paragraph.cells[0] += " " + stripped
    return out


def check(text: str, root: Path = ROOT) -> list[str]:
    """What the page names that does not exist, one message per name."""
    dirs = package_dirs()
    all_items = items(text)
    problems: list[str] = []
    imported: dict[str, object] = {}

    def load(module: str):
        if module not in imported:
            try:
                imported[module] = importlib.import_module(module)
            except Exception as error:  # a module that fails to import is reported, not raised
                imported[module] = ImportError(f"{type(error).__name__}: {error}")
        return imported[module]

    page_modules = []
    for item in all_items:
        for name in item.names():
            if is_path(name) and (m := module_of(name, dirs)):
                page_modules.append(m)
            elif MODULE_NAME.match(name):
                page_modules.append(name)

    for item in all_items:
        where = f"docs/architecture.md line {item.line}, {item.where}"
        paths = [n for n in item.names() if is_path(n)]
        item_modules = [m for n in paths if (m := module_of(n, dirs)) and path_exists(n, root)]
        item_modules += [n for n in item.names() if MODULE_NAME.match(n)]
        for name in paths:
            if not path_exists(name, root):
                problems.append(f"{where}: path `{name}` does not exist")
        for name in item.names():
            if MODULE_NAME.match(name) and isinstance(load(name), ImportError):
                problems.append(f"{where}: module `{name}` does not import ({load(name)})")
        defined_in = None
        if item.header and "defined in" in [h.lower() for h in item.header]:
            column = [h.lower() for h in item.header].index("defined in")
            defined_in = [m for n in item.names(item.cells[column]) if (m := module_of(n, dirs))]
            type_column = item.cells[0]
        for name in item.names():
            t = TYPE.match(name)
            if t:
                type_name, attribute = t.groups()
                if defined_in is not None and attribute is None and name in item.names(type_column):
                    problems += _check_defined(type_name, defined_in, where, load)
                    homes = defined_in
                else:
                    homes = item_modules + [m for m in page_modules if m not in item_modules]
                    owner = next((m for m in homes if hasattr_safe(load(m), type_name)), None)
                    if owner is None:
                        problems.append(
                            f"{where}: type `{type_name}` is not importable from "
                            f"{_modules(item_modules) or 'any module of the row'} nor from any "
                            "other module the page names"
                        )
                        continue
                    homes = [owner]
                if attribute:
                    owners = [m for m in homes if hasattr_safe(load(m), type_name)]
                    cls = getattr(load(owners[0]), type_name) if owners else None
                    if cls is not None and not hasattr(cls, attribute):
                        problems.append(f"{where}: `{type_name}` has no attribute `{attribute}`")
            elif IDENTIFIER.match(name) and item_modules and not MODULE_NAME.match(name):
                identifier = name.split("(")[0]
                if not any(hasattr_safe(load(m), identifier) for m in item_modules):
                    problems.append(
                        f"{where}: `{identifier}` is not defined in {_modules(item_modules)}"
                    )
    return problems


def hasattr_safe(module, name: str) -> bool:
    return not isinstance(module, ImportError) and hasattr(module, name)


def _modules(modules: list[str]) -> str:
    return ", ".join(dict.fromkeys(modules))


def _check_defined(type_name: str, modules: list[str], where: str, load) -> list[str]:
    if not modules:
        return [f"{where}: type `{type_name}` has no module in its 'defined in' cell"]
    for module in modules:
        obj = getattr(load(module), type_name) if hasattr_safe(load(module), type_name) else None
        if getattr(obj, "__module__", None) == module:
            return []
    found = next(
        (
            getattr(load(m), type_name).__module__
            for m in modules
            if hasattr_safe(load(m), type_name)
        ),
        None,
    )
    broken = [f"{m} ({load(m)})" for m in modules if isinstance(load(m), ImportError)]
    detail = (
        f"; it is imported there but defined in {found}"
        if found
        else f"; modules that do not import: {', '.join(broken)}"
        if broken
        else ""
    )
    return [f"{where}: type `{type_name}` is not defined in {_modules(modules)}{detail}"]


def test_architecture_page_names_exist():
    problems = check(DOC.read_text(encoding="utf-8"))
    assert not problems, "docs/architecture.md names what does not exist:\n" + "\n".join(problems)


def test_the_page_is_checked_at_all():
    """The checks see the page's tables: the types table's rows and their modules."""
    found = items(DOC.read_text(encoding="utf-8"))
    rows = [i for i in found if i.header and "defined in" in [h.lower() for h in i.header]]
    assert len(rows) >= 10
    names = {n for i in rows for n in i.names(i.cells[0])}
    assert {"TrackingResult", "TrackingSettings", "CalibrationResult"} <= names


STALE = """# Architecture

| folder | what |
|---|---|
| `torsion/cli/` | `torsion/cli/main.py` is the console script, `torsion/cli/gone.py` is not |

## Types that cross the layers

| type | defined in | made by | used by |
|---|---|---|---|
| `TrackingResult` (saved with its settings) | `ingest/tracking/track.py` | `track_run` | reports |
| `ModalResult`, `ResponseResult` | `model/modal.py` | the linear model | reports |
| `TrackingSettings` | `ingest/tracking/settings.py` | `TrackingSettings.no_such_method` | all |

## Where each kind of change goes

- A new physical element: `model/elements.py` (parameters, linearisation), its branch in
  `compile_network` and `compile_everything` (`model/nonlinear.py`).
- A module: `torsion.ingest.no_such_module`.
"""


def test_the_checker_finds_stale_names():
    problems = check(STALE)
    expected = [
        ("line 5,", "path `torsion/cli/gone.py` does not exist"),
        (
            "row '`TrackingResult`",
            "type `TrackingResult` is not defined in torsion.ingest.tracking.track; it is "
            "imported there but defined in torsion.ingest.tracking.result",
        ),
        ("row '`ModalResult`", "type `ResponseResult` is not defined in torsion.model.modal"),
        ("row '`TrackingSettings`", "`TrackingSettings` has no attribute `no_such_method`"),
        ("under 'Where each kind of change goes'", "path `model/elements.py` does not exist"),
        ("under 'Where each kind of change goes'", "`compile_everything` is not defined in"),
        ("under 'Where each kind of change goes'", "module `torsion.ingest.no_such_module`"),
    ]
    for place, message in expected:
        assert any(place in p and message in p for p in problems), (place, message, problems)
    assert len(problems) == len(expected), problems
    # the row's own names that exist are not reported
    assert not any("`ModalResult`" in p.split(": ", 1)[1] for p in problems)
    assert not any("`track_run`" in p or "`compile_network`" in p for p in problems)
