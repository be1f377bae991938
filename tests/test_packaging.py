"""Packaging: declared dependencies, the constraints file, package data (configs), ``python -m hybridloc_cli``,
the data root, and the OSM reader the loader uses."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from importlib.metadata import PackageNotFoundError, distribution, packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import hybridloc_cli
from hybridloc_cli import paths

REPO = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
RUNTIME = [Requirement(r) for r in PROJECT["dependencies"]]
DEV = [Requirement(r) for r in PROJECT["optional-dependencies"]["dev"]]
PINS_RE = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)==(?P<version>\S+)$")


def _third_party_imports(folder: Path) -> set[str]:
    """Top-level module names imported anywhere under ``folder`` (absolute imports only)."""
    found: set[str] = set()
    for py in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(py.read_text(), filename=str(py))):
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    local = {p.stem for p in folder.glob("*.py")} | {"hybridloc_cli"}
    return {m for m in found if m not in sys.stdlib_module_names and m not in local}


def _declared(reqs) -> set[str]:
    return {canonicalize_name(r.name) for r in reqs}


def _distributions_of(modules: set[str]) -> dict[str, set[str]]:
    dists = packages_distributions()
    return {m: {canonicalize_name(d) for d in dists.get(m, ())} for m in modules}


@pytest.mark.parametrize(("folder", "allowed"), [("hybridloc_cli", "runtime"), ("tests", "runtime+dev")])
def test_every_import_is_a_declared_dependency(folder, allowed):
    declared = _declared(RUNTIME) | (_declared(DEV) if allowed == "runtime+dev" else set())
    # an extra's packages count for the extra's owner (dask[distributed] brings distributed)
    declared |= {"distributed"} if "dask" in declared else set()
    undeclared = {m: d for m, d in _distributions_of(_third_party_imports(REPO / folder)).items()
                  if not d & declared}
    assert not undeclared, f"{folder} imports modules of undeclared distributions: {undeclared}"


def test_pillow_is_dev_only_and_runtime_code_does_not_import_pil():
    assert "pillow" in _declared(DEV) and "pillow" not in _declared(RUNTIME)
    assert "PIL" not in _third_party_imports(REPO / "hybridloc_cli")
    assert {"dask", "geopandas", "rosbags", "networkx"} <= _declared(RUNTIME) and "evo" in _declared(DEV)


def _pins() -> dict[str, str]:
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        m = PINS_RE.match(line.strip())
        assert m, f"constraints.txt: {line!r} is not NAME==VERSION"
        pins[canonicalize_name(m["name"])] = m["version"]
    return pins


def test_constraints_pin_every_dependency_within_pyproject_ranges():
    pins = _pins()
    for req in (*RUNTIME, *DEV):
        name = canonicalize_name(req.name)
        assert name in pins, f"constraints.txt does not pin {req.name}"
        assert req.specifier.contains(pins[name], prereleases=True), f"{name}=={pins[name]} violates {req}"
    assert not {"pip", "setuptools", "wheel", "hybridloc"} & set(pins)


def test_constraints_are_closed_over_what_the_pinned_packages_require():
    """Every requirement of every pinned package (as installed, where the installed version is the pinned
    one) is pinned too: no transitive dependency floats."""
    pins = _pins()
    checked, missing = 0, []
    for name, version in pins.items():
        try:
            dist = distribution(name)
        except PackageNotFoundError:
            continue
        if dist.version != version:
            continue
        checked += 1
        extras = {"distributed"} if name == "dask" else set()
        for raw in dist.requires or []:
            req = Requirement(raw)
            envs = [{"extra": e} for e in extras | {""}]
            if req.marker and not any(req.marker.evaluate(env) for env in envs):
                continue
            if canonicalize_name(req.name) not in pins | {"pip": "", "setuptools": "", "wheel": ""}:
                missing.append(f"{req.name} (required by {name})")
    assert checked > len(pins) // 2, "the environment does not hold the pinned versions; run make install"
    assert not missing, missing


def test_makefile_installs_with_the_constraints_and_can_refresh_them():
    text = (REPO / "Makefile").read_text()
    stamp_rule = next(line for line in text.splitlines() if line.startswith("$(STAMP):"))
    assert "$(CONSTRAINTS)" in stamp_rule and "pyproject.toml" in stamp_rule
    assert "pip install --quiet -c $(CONSTRAINTS) -e '.[dev]'" in text
    assert re.search(r"^lock:", text, re.M) and "mktemp -d" in text and "pip\" freeze --exclude hybridloc" in text
    assert "make lock" in (REPO / "README.md").read_text()


def test_configs_are_package_data_without_a_second_copy():
    pkg = paths.configs_dir()
    assert pkg == REPO / "hybridloc_cli" / "configs"
    assert pkg.is_symlink() and pkg.resolve() == (REPO / "configs").resolve()  # one copy of each file
    assert (pkg / "paper_osm.yaml").is_file() and (pkg / "indoor_all.yaml").is_file()
    from hybridloc_cli.evaluation import bench, reproduce

    assert reproduce.EXPERIMENTS_DIR == pkg / "experiments" and (reproduce.EXPERIMENTS_DIR / "reproduce.yaml").is_file()
    assert bench.KITTI_CONFIG.parent == pkg and bench.INDOOR_CONFIG.is_file()
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "resources/*" not in data["hybridloc_cli"]


def test_python_dash_m_runs_the_cli():
    out = subprocess.run([sys.executable, "-m", "hybridloc_cli", "--version"], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == f"hybridloc, version {hybridloc_cli.__version__}"
    bad = subprocess.run([sys.executable, "-m", "hybridloc_cli", "eval", "/nonexistent-dir"], capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_data_root_is_only_the_environment_and_shared_data_next_to_repo_or_cwd(tmp_path, monkeypatch):
    assert "/work" not in (REPO / "hybridloc_cli" / "paths.py").read_text()
    checkout = tmp_path / "clone"
    (checkout / "sub").mkdir(parents=True)
    monkeypatch.delenv("HYBRIDLOC_DATA", raising=False)
    monkeypatch.setattr(paths, "REPO_ROOT", checkout)
    monkeypatch.chdir(checkout / "sub")
    assert paths.data_root() is None
    assert "HYBRIDLOC_DATA unset" in paths.describe_data_root()
    next_to_cwd = checkout / "shared" / "data"  # ../shared/data relative to the cwd
    next_to_cwd.mkdir(parents=True)
    assert paths.data_root() == next_to_cwd.resolve()
    next_to_repo = tmp_path / "shared" / "data"  # ../shared/data relative to the checkout wins
    next_to_repo.mkdir(parents=True)
    assert paths.data_root() == next_to_repo.resolve()
    elsewhere = tmp_path / "mydata"
    elsewhere.mkdir()
    monkeypatch.setenv("HYBRIDLOC_DATA", str(elsewhere))
    assert paths.data_root() == elsewhere.resolve()
    monkeypatch.setenv("HYBRIDLOC_DATA", str(tmp_path / "missing"))
    assert paths.data_root() is None  # an explicit wrong setting never falls back


@pytest.mark.slow
def test_an_installed_wheel_has_the_configs_and_runs(tmp_path):
    """Build the wheel, install it (no dependencies: they are this environment's) into a folder and use it from
    outside the repository: the configs reproduce/bench read come from the installed package."""
    wheels, site = tmp_path / "wheels", tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    build = subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(REPO)], capture_output=True,
                           text=True)
    if build.returncode and "Could not find a version" in build.stderr and os.environ.get("CI") != "true":
        pytest.skip("no package index reachable to fetch setuptools for the build")
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next(wheels.glob("hybridloc-*.whl"))
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True)
    expected = sorted(str(p.relative_to(REPO / "configs")) for p in (REPO / "configs").rglob("*.yaml"))
    code = (
        "import sys, hybridloc_cli, pathlib\n"
        "from hybridloc_cli.paths import configs_dir, REPO_ROOT\n"
        "from hybridloc_cli.evaluation import reproduce, bench\n"
        f"assert hybridloc_cli.__file__.startswith({str(site)!r}), hybridloc_cli.__file__\n"
        "assert REPO_ROOT is None\n"
        "d = configs_dir()\n"
        f"assert str(d).startswith({str(site)!r}) and not d.is_symlink()\n"
        "print(sorted(str(p.relative_to(d)) for p in d.rglob('*.yaml')))\n"
        "assert reproduce.EXPERIMENTS_DIR == d / 'experiments' and (d / 'experiments' / 'reproduce.yaml').is_file()\n"
        "assert bench.KITTI_CONFIG.is_file() and bench.INDOOR_CONFIG.is_file()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == str(expected)
    cli = subprocess.run([sys.executable, "-m", "hybridloc_cli", "--help"], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert cli.returncode == 0 and "reproduce" in cli.stdout


def test_osm_xml_is_read_by_pyosmium():
    from hybridloc_cli.maps import osm
    from hybridloc_cli.maps.loader import READERS

    assert READERS["osm"] is osm.read_osm_xml_pyosmium and READERS["osm-pbf"] is osm.read_osm_pbf


@pytest.mark.realdata
@pytest.mark.parametrize("name", ["osm_kaiserslautern/kaiserslautern_cc.osm.gz",
                                  "osm_osmnx_testdata/West-Oakland_2017-10-10.osm.bz2"])
def test_pyosmium_and_osmnx_give_the_same_map(real_data, name, monkeypatch):
    """The registered pyosmium XML reader against the osmnx one, through the whole loader: same buildings,
    heights, warnings and facades (West-Oakland has the relations osmnx would crash on)."""
    import numpy as np

    from hybridloc_cli.maps import load_map, loader, osm

    fast = load_map(real_data / name)
    monkeypatch.setitem(loader.READERS, "osm", osm.read_osm_xml)
    ref = load_map(real_data / name)
    assert [b.id for b in fast.buildings] == [b.id for b in ref.buildings]
    assert [b.height_m for b in fast.buildings] == [b.height_m for b in ref.buildings]
    assert sorted(fast.warnings) == sorted(ref.warnings)
    assert len(fast.facades) == len(ref.facades)
    assert np.isclose(fast.facades.length.sum(), ref.facades.length.sum(), rtol=1e-12)
    assert len(fast.streets) == len(ref.streets)
