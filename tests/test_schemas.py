"""The published JSON Schemas: the bundled files and the scenario template validate;
files the loaders refuse for a layout, type or range reason are refused by the
schema too; files the loaders accept are accepted by it."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import jsonschema
import pytest

from zmpguard.codegen import bundled_robots, load_description
from zmpguard.codegen.scenario_template import scenario_template
from zmpguard.runtime.errors import DescriptionError, ScenarioError
from zmpguard.runtime.inputs import load_yaml
from zmpguard.runtime.scenario import bundled_scenarios, load_scenario
from zmpguard.runtime.schemas import SCHEMAS, load_schema, schema_path

_ROOT = Path(__file__).resolve().parent.parent


def _validator(name: str) -> jsonschema.Draft202012Validator:
    schema = load_schema(name)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_schemas_are_installed_and_valid():
    for name in SCHEMAS:
        assert Path(schema_path(name)).is_file()
        _validator(name)


@pytest.mark.parametrize("robot", bundled_robots())
def test_bundled_descriptions_validate(robot):
    data = load_yaml((_ROOT / "codegen" / "robots" / f"{robot}.yaml").read_text(encoding="utf-8"), robot)
    _validator("description").validate(data)
    _validator("description").validate(load_description(robot).to_dict())


@pytest.mark.parametrize("name", bundled_scenarios())
def test_bundled_scenarios_validate(name):
    data = load_yaml((_ROOT / "runtime" / "scenarios" / f"{name}.yaml").read_text(encoding="utf-8"), name)
    _validator("scenario").validate(data)


@pytest.mark.parametrize("robot", ["single_joint", "humanoid8"])
def test_template_validates(robot):
    _validator("scenario").validate(load_yaml(scenario_template(load_description(robot)), "template"))


_DESC_BAD = [
    lambda d: d.__setitem__("name", "x" * 65),
    lambda d: d.__setitem__("name", "-x"),
    lambda d: d.__setitem__("gravity", -9.81),
    lambda d: d.__setitem__("extra", 1),
    lambda d: d["links"][1].__setitem__("mass", 0.0),
    lambda d: d["links"][1].__setitem__("mass", "heavy"),
    lambda d: d["links"][1].__setitem__("inertia", -1.0),
    lambda d: d["links"][1].__setitem__("com", [0.0]),
    lambda d: d["links"][1].__setitem__("com", [1e200, 0.0]),
    lambda d: d["links"][1]["joint"].__setitem__("axis", "x"),
    lambda d: d["links"][1]["joint"].__setitem__("K", 0),
    lambda d: d["links"][1]["joint"].__setitem__("limits", [-1e9, 1.0]),
    lambda d: d["links"][1].pop("mass"),
    lambda d: d["links"][1].pop("joint"),
    lambda d: d.pop("support"),
]


@pytest.mark.parametrize("k", range(len(_DESC_BAD)))
def test_schema_and_loader_agree_on_descriptions(k):
    d = load_description("single_joint").to_dict()
    _DESC_BAD[k](d)
    with pytest.raises(DescriptionError):
        load_description(d)
    assert not _validator("description").is_valid(d)


_SC = {"robot": "single_joint", "duration": 1.0, "dt": 0.001, "bounds": [-0.1, 0.1]}
_SC_BAD = [
    {"controller": {"law": ["weighted"]}},
    {"controller": {"switching": "fast"}},
    {"pushes": 5},
    {"pushes": [{"t": 0.5, "point": "tip"}]},
    {"gains": {"omega": 1e200}},
    {"gains": {"omega": 7.0, "KP": 1.0}},
    {"dt": 1e-12},
    {"duration": -1.0},
    {"unknown": 1},
    {"trajectory": {"posture": {}}},
    {"bounds": [0.0]},
    {"constraints": {"joint_limits": "yes"}},
]


@pytest.mark.parametrize("k", range(len(_SC_BAD)))
def test_schema_and_loader_agree_on_scenarios(k):
    data = {**copy.deepcopy(_SC), **_SC_BAD[k]}
    with pytest.raises(ScenarioError):
        load_scenario(data, ["ankle"], ["tip"], (-0.1, 0.1), limits=[(-math.pi, math.pi)])
    assert not _validator("scenario").is_valid(data)


def test_schema_accepts_what_the_loader_accepts():
    data = {**copy.deepcopy(_SC), "contact": {"friction": 1.0},
            "pushes": [{"t": 0.5, "point": "tip", "impulse": [1.0, 0.0], "duration": 0.01}],
            "controller": {"law": "nearest", "sing_tol": 1e-9}, "gains": {"KP": 1.0, "KD": {"ankle": 2.0}, "KA": 3.0}}
    load_scenario(data, ["ankle"], ["tip"], (-0.1, 0.1), limits=[(-math.pi, math.pi)])
    _validator("scenario").validate(data)
