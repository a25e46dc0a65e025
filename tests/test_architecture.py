"""Imports flow one way: paper <- learning <- domains <- driving <- experiments <- study / cli.

Every import is resolved to the richpref module it reaches, whatever its form (``import
richpref.x``, ``from richpref import x``, ``from . import y``, ``from ..x import y``, inside a
function or an ``if TYPE_CHECKING:`` block alike), and the layer of that module must be one
the importing layer may use (:data:`LAYERS`). ``paths`` (the output-path checks) sits at the
bottom beside ``paper``, for every layer but the learning core, which does no I/O. ``authors``
(the authors' code's constants, for reproducing their reading) sits there too, for the domain
and everything above it: the learning core implements the paper's equations, not their code.
``errors`` (the one error root, :class:`richpref.errors.RichprefError`, and every error under
it) is a bottom layer for every layer.
``resources`` (how much memory a selection table may take) is a bottom layer for every layer,
the learning core included: it reads the machine, so the core need not import ``os``.
``domains`` (the domain protocol, the generic builder, the Gymnasium adapter) sits between the
learning core and the driving domain, which uses its generic pieces.
"""

import ast
import pathlib
import textwrap

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "src" / "richpref"
LAYERS = {
    "__init__": set(),  # richpref/__init__.py runs before every module: it imports none
    "paper": set(),  # the paper's constants, for every layer
    "paths": {"errors", "extras"},  # checks of output paths: I/O, so not for the learning core
    "authors": set(),  # the authors' code's constants, for their reading
    "resources": set(),  # the memory the machine has to spare, for every layer
    "errors": set(),  # the one error root and every error under it, for every layer
    "extras": {"errors"},  # what each layer needs beyond the core, checked on import
    "compilation": set(),  # JAX's persistent compilation cache, for the layers that compile
    "learning": {"paper", "resources", "errors", "extras"},
    "toy": {"errors", "extras", "paper", "resources", "learning"},
    "domains": {
        "errors",
        "extras",
        "paper",
        "resources",
        "paths",
        "learning",
    },  # protocol, generic build
    "driving": {
        "errors",
        "extras",
        "compilation",
        "paper",
        "resources",
        "authors",
        "paths",
        "learning",
        "domains",
    },
    "experiments": {
        "errors",
        "extras",
        "compilation",
        "paper",
        "resources",
        "authors",
        "paths",
        "learning",
        "toy",
        "domains",
        "driving",
    },
    "study": {
        "errors",
        "extras",
        "compilation",
        "paper",
        "resources",
        "authors",
        "paths",
        "learning",
        "toy",
        "domains",
        "driving",
        "experiments",
    },
    "cli": {
        "errors",
        "extras",
        "compilation",
        "paper",
        "resources",
        "authors",
        "paths",
        "learning",
        "toy",
        "domains",
        "driving",
        "experiments",
        "study",
    },
}
"""Each layer (a subpackage or top-level module of richpref) and the layers it may import."""
IO_MODULES = {"os", "io", "pathlib", "json", "pickle", "logging", "sys", "shutil", "subprocess"}


def module_name(path: pathlib.Path) -> tuple[str, bool]:
    """The dotted name of the module at ``path``, and whether it is a package's ``__init__``."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def resolve_imports(tree: ast.AST, module: str, *, is_package: bool = False) -> list[tuple]:
    """Every import in ``tree`` as ``(line, absolute module name)``.

    Relative imports are resolved against ``module`` (its own name when ``is_package``, for
    an ``__init__.py``; else its parent package). ``from richpref import x`` reaches
    ``richpref.x``; ``from pkg.mod import name`` reaches ``pkg.mod`` (a name inside a module
    is in that module's layer). A relative import above the top-level package reaches
    ``None``.
    """
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module
            if node.level:
                parents = package.split(".") if package else []
                if node.level - 1 >= len(parents):
                    found.append((node.lineno, None))
                    continue
                parents = parents[: len(parents) - node.level + 1]
                base = ".".join([*parents, base] if base else parents)
            if "." in base:
                found.append((node.lineno, base))
            else:  # a top-level package: each imported name may be one of its modules
                found.extend((node.lineno, f"{base}.{alias.name}") for alias in node.names)
    return found


def layer_of(name: str) -> str | None:
    """The richpref layer a module name is in, or None when it is outside richpref."""
    parts = name.split(".")
    if parts[0] != "richpref":
        return None
    return parts[1] if len(parts) > 1 else "__init__"


def violations(source: str, module: str, *, is_package: bool = False) -> list[str]:
    """What is wrong with the imports of ``source``, the code of module ``module``."""
    layer = layer_of(module)
    found = []
    for line, name in resolve_imports(ast.parse(source), module, is_package=is_package):
        where = f"{module}, line {line}"
        if name is None:
            found.append(f"{where}: a relative import beyond the richpref package")
            continue
        target = layer_of(name)
        if target is None or target == layer or target.startswith("__"):
            continue  # outside richpref, in the same layer, or richpref itself (__version__)
        if target not in LAYERS:
            found.append(f"{where}: {name} is in no layer of LAYERS")
        elif target not in LAYERS[layer]:
            found.append(f"{where}: {layer} must not import {name}")
    return found


def _layer(path: pathlib.Path) -> str:
    return path.relative_to(PACKAGE).parts[0].removesuffix(".py")


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_is_in_a_layer():
    assert {_layer(p) for p in MODULES} <= set(LAYERS)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_flow_one_way(path):
    module, is_package = module_name(path)
    assert violations(path.read_text(), module, is_package=is_package) == []


def test_learning_core_does_no_io():
    for path in (PACKAGE / "learning").rglob("*.py"):
        tree = ast.parse(path.read_text())
        module, is_package = module_name(path)
        tops = {
            name.split(".")[0] for _, name in resolve_imports(tree, module, is_package=is_package)
        }
        assert not tops & IO_MODULES, f"{path.name} imports {tops & IO_MODULES}"
        calls = [
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and getattr(n.func, "id", None) in {"print", "open"}
        ]
        assert not calls, f"{path.name} calls print/open"


# ---------------------------------------------------------------- the checker itself
@pytest.mark.parametrize(
    ("source", "module", "is_package"),
    [
        ("import richpref.study", "richpref.learning.belief", False),
        ("import richpref.driving.world as world", "richpref.learning.belief", False),
        ("import numpy, richpref.experiments", "richpref.driving.pool", False),
        ("from richpref.study.service import Study", "richpref.experiments.runner", False),
        ("from richpref import driving", "richpref.learning.belief", False),
        ("from richpref import paper, study", "richpref.driving.pool", False),
        ("from ..driving import world", "richpref.learning.belief", False),
        ("from ..driving.world import CAR_LENGTH", "richpref.learning.belief", False),
        ("from .. import experiments", "richpref.driving.pool", False),
        ("from ..cli import app", "richpref.study.web", False),
        ("from ..driving import world", "richpref.learning", True),
        ("from .. import study", "richpref.experiments", True),
        ("from . import learning", "richpref.paper", False),
        ("from richpref import learning", "richpref.paper", False),
        ("import richpref.study", "richpref", True),
        ("def f():\n    from richpref import study", "richpref.driving.pool", False),
        ("if TYPE_CHECKING:\n    from ..study import Study", "richpref.driving.pool", False),
        ("from richpref import elsewhere", "richpref.study.web", False),
        ("from ... import driving", "richpref.learning.belief", False),
    ],
)
def test_the_checker_reports_each_form_of_a_violating_import(source, module, is_package):
    found = violations(textwrap.dedent(source), module, is_package=is_package)
    assert len(found) == 1, found
    assert found[0].startswith(f"{module}, line {source.count(chr(10)) + 1}:")


@pytest.mark.parametrize(
    ("source", "module", "is_package"),
    [
        ("import numpy\nfrom os import path", "richpref.learning.belief", False),
        ("from . import acquisition\nfrom .belief import Belief", "richpref.learning.x", False),
        ("from . import acquisition", "richpref.learning", True),
        ("from .. import paper\nfrom richpref import paper", "richpref.learning.belief", False),
        ("import richpref.learning.belief", "richpref.learning.acquisition", False),
        ("from ..learning import Learner", "richpref.driving.pool", False),
        ("from richpref import __version__", "richpref.cli", False),
        ("from richpref import driving, learning", "richpref.experiments.runner", False),
        ("from ..experiments.users import SimulatedUser", "richpref.study.simulate", False),
        ("from richpref.study.commands import study_app", "richpref.cli", False),
    ],
)
def test_the_checker_allows_imports_down_the_layers(source, module, is_package):
    assert violations(source, module, is_package=is_package) == []


def test_relative_imports_resolve_against_the_package():
    def names(source, module, is_package=False):
        tree = ast.parse(source)
        return [name for _, name in resolve_imports(tree, module, is_package=is_package)]

    assert names("from ..x import y", "richpref.study.web") == ["richpref.x"]
    assert names("from . import y, z", "richpref.study.web") == ["richpref.study"]
    assert names("from . import y", "richpref.study", True) == ["richpref.study"]
    assert names("from .. import driving", "richpref.study.web") == ["richpref.driving"]
    assert names("from .. import driving", "richpref.study", True) == ["richpref.driving"]
    assert names("from . import study", "richpref.paper") == ["richpref.study"]
    assert names("from richpref import a, b", "richpref.cli") == ["richpref.a", "richpref.b"]


# ------------------------------------------------------------------ the domain seam
ABOVE_DOMAINS = ("experiments", "study", "cli")
"""The layers above the one Domain: they read its common fields, never a kind's classes."""
DOMAIN_TYPES = {
    "Domain",
    "DomainExtension",
    "DrivingExtension",
    "DrivingSource",
    "Environments",
    "GymnasiumSource",
    "FeatureDomain",
    "DrivingDomain",
}
"""Classes whose ``isinstance`` would branch on the kind of a domain."""
DRIVING_SEAM = {"DrivingExtension", "DrivingSource", "Environments", "driving_parts", "extension"}
"""The driving domain's own parts: only its extension points above ``domains/`` name them."""
DRIVING_EXTENSION_POINTS = {"richpref.study._driving"}
"""The modules above ``domains/`` that are the driving domain's extension points."""


def seam_violations(source: str, module: str) -> list[str]:
    """Where ``source`` (a module above ``domains/``) branches on, or opens, a domain's kind."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) in (
            "isinstance",
            "issubclass",
        ):
            kinds = node.args[1] if len(node.args) > 1 else None
            names = {
                getattr(n, "id", getattr(n, "attr", None))
                for n in ast.walk(kinds)
                if isinstance(n, ast.Name | ast.Attribute)
            }
            if names & DOMAIN_TYPES:
                found.append(f"{module}, line {node.lineno}: isinstance on {names & DOMAIN_TYPES}")
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) in ("getattr", "hasattr"):
            target = node.args[0] if node.args else None
            if isinstance(target, ast.Name) and target.id == "domain":
                found.append(f"{module}, line {node.lineno}: {node.func.id} on the domain")
        named = set()
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("richpref."):
            named = {alias.name for alias in node.names}
        elif isinstance(node, ast.Attribute):
            named = {node.attr}
        elif isinstance(node, ast.Name):
            named = {node.id}
        if named & DRIVING_SEAM and module not in DRIVING_EXTENSION_POINTS:
            found.append(f"{module}, line {node.lineno}: names {named & DRIVING_SEAM}")
    return found


SEAM_MODULES = [p for p in MODULES if _layer(p) in ABOVE_DOMAINS]


@pytest.mark.parametrize("path", SEAM_MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_nothing_above_domains_branches_on_the_kind_of_domain(path):
    """One Domain: no ``isinstance`` on a domain class, no ``getattr`` fallback on the domain,
    and the driving domain's parts named only by its own extension points."""
    assert seam_violations(path.read_text(), module_name(path)[0]) == []


@pytest.mark.parametrize(
    "source",
    [
        "if isinstance(domain, FeatureDomain):\n    pass",
        "ok = isinstance(d, (Domain, int))",
        "names = getattr(domain, 'feature_names', ())",
        "from richpref.driving.pool import DrivingExtension",
        "starts = domain.extension.train.starts if driving_parts(domain) else 0",
    ],
)
def test_the_seam_checker_reports_each_branch(source):
    assert seam_violations(source, "richpref.study.service")
    assert not seam_violations("x = domain.feature_names", "richpref.study.service")


BLOCK_DECLARATIONS = {"richpref.study.blocks"}
"""Where the study's kinds of block are declared: the one module that may name them."""
STATIC = PACKAGE / "study" / "static"


def block_names_written(source: str) -> list[int]:
    """The lines where ``source`` writes a block kind's name as a string (docstrings aside)."""
    from richpref.study.blocks import BLOCKS

    tree = ast.parse(source)
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and node.value in BLOCKS and id(node) not in docstrings
    ]


STUDY_MODULES = [
    p for p in MODULES if _layer(p) == "study" and "migrations" not in p.relative_to(PACKAGE).parts
]


@pytest.mark.parametrize("path", STUDY_MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_only_the_block_declarations_name_a_block(path):
    """Blocks are data: the study reads a block's kind, and never writes its name."""
    if module_name(path)[0] in BLOCK_DECLARATIONS:
        return
    assert block_names_written(path.read_text()) == []


def test_the_browser_names_no_block():
    for path in STATIC.glob("*.js"):
        text = path.read_text()
        assert '"rich"' not in text and '"comparison"' not in text, path


def test_the_block_checker_reports_a_written_name():
    assert block_names_written('if block == "rich":\n    pass') == [1]
    assert block_names_written('def f():\n    "rich"\n') == []  # a docstring
