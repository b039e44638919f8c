"""hosc-run against generated bad input: every field of every named scenario, through main() and load_scenario.

The inputs are generated from the scenario's schema (hosc.scenario.Scenario and the configs it composes, Drake's
structs included), so that a new field is fuzzed without editing this file: numbers over the whole finite range
(far outside any field's range, at its edges, of the wrong sign, integers where floats belong), NaN and the
infinities, the strings of the named scenarios and others, values of the wrong type, lists of other lengths,
unknown keys, junk text, several fields at once (the rules between fields), in --scenario_text or in the scenario
file, over each named scenario. Each input goes through hosc-run's main() with the construction of the simulation
replaced, so that nothing is built or simulated:

- an input main() rejects exits with status 2 and one line, `hosc-run: error: ...`, that names a field the input
  set; a number reported out of range lies outside the range the line states;
- an input main() accepts reaches the construction of the simulation with a scenario that round-trips through YAML
  and whose parts that Drake consumes (the plant and simulator configs, the random seed) Drake accepts.

Hypothesis runs derandomized, with a fixed number of examples (tests/conftest.py), so that every run tries the same
inputs.
"""

import contextlib
import copy
import dataclasses as dc
import io
import math
import re
import typing
from unittest import mock

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.common import RandomGenerator
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

import hosc
from hosc.apps import run
from hosc.scenario import (
    Scenario,
    _fields_of,
    default_scenario_file,
    dump_scenario,
    load_scenario,
    scenario_field_paths,
    scenario_names,
)

NAMES = scenario_names(default_scenario_file())
FIELDS = scenario_field_paths()


def _entry_texts() -> dict[str, str]:
    """Each named scenario's entry as the packaged file writes it (its lines up to the next entry)."""
    with open(default_scenario_file()) as f:
        lines = f.read().splitlines(keepends=True)
    starts = [i for i, line in enumerate(lines) if re.match(r"[A-Za-z_]\w*:", line)]
    return {
        lines[start].split(":")[0]: "".join(lines[start:end])
        for start, end in zip(starts, [*starts[1:], len(lines)], strict=True)
    }


class _Bases(dict):
    strings: list[str]  # every string the named scenarios set

    def __repr__(self) -> str:  # Hypothesis prints the arguments of a failing example.
        return "bases"


@pytest.fixture(scope="module")
def bases(tmp_path_factory) -> dict:
    """Per named scenario: a scenario file of that entry alone (main() then reads a short file, not all of them),
    its entry as written, and the whole scenario as data (every field)."""
    folder = tmp_path_factory.mktemp("scenarios")
    result = _Bases()
    for name, text in _entry_texts().items():
        path = folder / f"{name}.yaml"
        path.write_text(text)
        scenario = load_scenario(scenario_name=name)
        assert dump_scenario(load_scenario(filename=str(path), scenario_name=name)) == dump_scenario(scenario)
        result[name] = {"file": str(path), "entry": yaml.safe_load(text)[name], "data": _data(scenario)}
    assert list(result) == NAMES
    result.strings = sorted(set().union(*(_strings(base["data"]) for base in result.values())) - {""})
    return result


def _data(config) -> dict:
    return yaml.safe_load(yaml_dump_typed(config))


def _item_type(kind):
    return typing.get_args(kind)[0] if typing.get_origin(kind) is list else None


def _strings(value) -> set[str]:
    """Every string in a scenario's data (choices of method, legs, joints, channels): in other fields they try the
    rules between fields and the choices, beside arbitrary text."""
    if isinstance(value, str):
        return {value}
    if isinstance(value, dict):
        return set().union(*map(_strings, value.values()))
    if isinstance(value, list):
        return set().union(*map(_strings, value))
    return set()


WRONG_TYPES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-3, 3),
    st.text(max_size=4),
    st.lists(st.integers(0, 2), max_size=2),
    st.dictionaries(st.sampled_from(["a", "kind"]), st.integers(0, 2), min_size=1, max_size=1),
)
# Numbers as YAML 1.2 writes them and PyYAML's YAML 1.1 reads as strings (1e5, +2.5E-3).
EXPONENT_NUMBERS = st.from_regex(r"\A[-+]?(\d{1,3}(\.\d{0,2})?|\.\d{1,2})[eE][-+]?\d{1,3}\Z")


def _numbers(kind, current):
    """Values for a number field whose value in the base is `current`."""
    if kind is int:
        near = st.integers(current - 100, current + 100) if isinstance(current, int) else st.integers(-100, 100)
        return st.one_of(st.integers(), near, st.floats(allow_nan=False, allow_infinity=False))
    near = st.floats(-1.0, 1.0)
    if isinstance(current, (int, float)) and math.isfinite(current):
        spread = 2.0 * abs(current) + 1.0
        near = st.floats(current - spread, current + spread)
    return st.one_of(
        st.floats(allow_nan=False, allow_infinity=False),
        near,
        st.integers(-(10**6), 10**6),
        st.sampled_from([math.nan, math.inf, -math.inf, "1e400", "-1e400"]),
        EXPONENT_NUMBERS,
    )


def _values(kind, current, strings: list[str]):
    """A strategy for a value of a field of type `kind` (its value in the base: `current`), right or wrong; strings
    are drawn from `strings` or arbitrary."""
    item = _item_type(kind)
    if kind in (int, float):
        right = _numbers(kind, current)
    elif kind is bool:
        right = st.booleans()
    elif kind is str:
        right = st.one_of(st.sampled_from(strings), st.text(max_size=12))
    elif item is not None:
        current = current if isinstance(current, list) else []
        right = st.lists(_values(item, current[0] if current else None, strings), max_size=max(6, len(current) + 2))
        if current:
            right = st.one_of(right, _one_replaced(current, item, strings))
    else:
        raise AssertionError(f"no values for fields of type {kind}")
    return st.one_of(right, right, WRONG_TYPES)


@st.composite
def _one_replaced(draw, current: list, item, strings: list[str]):
    index = draw(st.integers(0, len(current) - 1))
    changed = list(current)
    changed[index] = draw(_values(item, current[index], strings))
    return changed


@dc.dataclass
class Change:
    """One field set to a value: `override` is the YAML mapping that sets it, `name` how a message names it."""

    override: dict
    name: str


@st.composite
def _field_change(draw, template: str, data: dict, strings: list[str], schema=Scenario):
    """A change of the field `template` (scenario_field_paths' spelling) of `data`, a scenario (or a `schema`)."""
    node, keys, names = data, [], []
    segments = template.split(".")
    for depth, segment in enumerate(segments):
        if segment.startswith("{"):
            segment = draw(st.sampled_from(segment[1:-1].split(",")))
        name = segment.removesuffix("[]")
        kind = _fields_of(schema)[name]
        keys.append(name)
        names.append(name)
        if depth == len(segments) - 1:
            value = draw(_values(kind, node.get(name), strings))
            break
        if segment.endswith("[]"):
            # Lists are written whole: the base's entries (or new ones at their defaults), one of them changed.
            schema = _item_type(kind)
            items = [copy.deepcopy(entry) for entry in node[name]]
            length = draw(st.integers(0, len(items) + 2))
            items = (items + [_data(schema()) for _ in range(length)])[:length]
            if not items:
                return Change(_nested(keys, []), ".".join(names))
            index = draw(st.integers(0, length - 1))
            rest = draw(_field_change(".".join(segments[depth + 1 :]), items[index], strings, schema))
            items[index] = _merged(items[index], rest.override)
            # A list of another length is a change of the whole list; else of its one entry.
            entry = f"[{index}].{rest.name}" if length == len(node[name]) else ""
            return Change(_nested(keys, items), ".".join(names) + entry)
        schema, node = kind, node[name]
    return Change(_nested(keys, value), ".".join(names))


def _nested(keys: list, value):
    for key in reversed(keys):
        value = {key: value}
    return value


def _merged(base: dict, override: dict) -> dict:
    """override over base, mappings merged key by key, everything else replaced (as the scenario loader does)."""
    merged = dict(base)
    for key, value in override.items():
        both = isinstance(merged.get(key), dict) and isinstance(value, dict)
        merged[key] = _merged(merged[key], value) if both else value
    return merged


def _overlaps(a: dict, b: dict) -> bool:
    """Whether two overrides set the same field (or one sets a list or mapping the other sets inside)."""
    return any(
        key in b and not (isinstance(a[key], dict) and isinstance(b[key], dict) and not _overlaps(a[key], b[key]))
        for key in a
    )


def _config_paths(schema=Scenario, prefix=()) -> list[tuple[str, ...]]:
    """Every mapping of the schema: the scenario and each config in it (list entries excluded)."""
    paths = [prefix]
    for name, kind in _fields_of(schema).items():
        if _fields_of(kind) is not None:
            paths += _config_paths(kind, (*prefix, name))
    return paths


@st.composite
def _structural_change(draw):
    """An unknown key in one of the configs, or a config that is no mapping."""
    path = draw(st.sampled_from(_config_paths()))
    schema = Scenario
    for name in path:
        schema = _fields_of(schema)[name]
    if path and draw(st.booleans()):
        value = draw(st.one_of(st.none(), st.integers(), st.text(max_size=4), st.lists(st.integers(), max_size=2)))
        return Change(_nested(list(path), value), ".".join(path))
    key = draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=10))
    if key in _fields_of(schema):
        key += "_unknown"
    return Change(_nested([*path, key], draw(WRONG_TYPES)), ".".join((*path, key)))


class _BuildInterceptedError(Exception):
    """Raised in place of building the simulation: main() accepted the input."""


def _main(argv: list[str]):
    """hosc-run's main(argv) without the simulation: (exit status or the scenario it would build, stderr).

    main() also limits the BLAS threads, as tests/conftest.py has done for the session: that is left out, as it takes
    most of main()'s time before the simulation.
    """
    built = []

    def make_simulation(scenario, **_):
        built.append(scenario)
        raise _BuildInterceptedError

    stderr = io.StringIO()
    with (
        mock.patch.object(hosc, "MakeSimulation", make_simulation),
        mock.patch.object(hosc, "LimitBlasThreads", lambda: None),
        contextlib.redirect_stderr(stderr),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        try:
            run.main(argv)
        except SystemExit as status:
            return status.code, stderr.getvalue()
        except _BuildInterceptedError:
            return built[0], stderr.getvalue()
    raise AssertionError("main() returned without exiting")


def _text(override: dict) -> str:
    return yaml.safe_dump(override, default_flow_style=True, width=math.inf).strip()


_OUT_OF_RANGE = re.compile(r"(?P<field>[\w.\[\]]+)=(?P<value>\S+) is out of range; allowed: (?P<allowed>.+)")
_NUMBER = r"-?(?:\d+(?:\.\d*)?(?:e[-+]?\d+)?|inf)"
# `low <= field <= high`, `low < field`, `field > low`, ... (at least one bound).
_BOUNDED = re.compile(
    rf"(?:(?P<low>{_NUMBER}) (?P<low_sign><=?) (?P<field>[\w.\[\]]+)(?: (?P<sign><=?) (?P<bound>{_NUMBER}))?"
    rf"|(?P<field_alone>[\w.\[\]]+) (?P<sign_alone>[<>]=?) (?P<bound_alone>{_NUMBER}))"
)
_COMPARE = {"<": float.__lt__, "<=": float.__le__, ">": float.__gt__, ">=": float.__ge__}


def _within(value: float, allowed: re.Match) -> bool:
    """Whether value meets the range a message states."""
    if allowed["field_alone"] is not None:
        return _COMPARE[allowed["sign_alone"]](value, float(allowed["bound_alone"]))
    ok = _COMPARE[allowed["low_sign"]](float(allowed["low"]), value)
    if allowed["sign"] is not None:
        ok &= _COMPARE[allowed["sign"]](value, float(allowed["bound"]))
    return ok


def _check_rejection(message: str, names: list[str]) -> None:
    """The line names a field the input set and, for a number out of range, states a range that excludes it."""
    assert any(name in message for name in names), f"the message names none of {names}: {message}"
    out_of_range = _OUT_OF_RANGE.fullmatch(message)
    if out_of_range is None:
        return
    field = out_of_range["field"]
    stated = [
        match
        for match in _BOUNDED.finditer(out_of_range["allowed"])
        if field.endswith(match["field"] or match["field_alone"])
    ]
    assert stated, f"the range is not stated: {message}"
    assert not _within(float(out_of_range["value"]), stated[0]), f"the value is inside the stated range: {message}"


def _check_accepted(scenario: Scenario, changed: set[str]) -> None:
    """An accepted scenario round-trips through YAML, and Drake takes what it consumes of it.

    Of the scenario, the top-level fields the input set (`changed`) are round-tripped, each alone in a scenario of
    that one field: Drake writes and reads each field on its own, and a whole scenario takes 30 ms
    (tests/test_scenario.py round-trips each named scenario whole, through dump_scenario and load_scenario_text).
    """
    kinds = _fields_of(Scenario)
    for name in changed:
        default = dc.field(default_factory=lambda name=name: getattr(Scenario(), name))
        schema = dc.make_dataclass(f"Only_{name}", [(name, kinds[name], default)])
        text = yaml_dump_typed(schema(getattr(scenario, name)))
        assert yaml_dump_typed(yaml_load_typed(schema=schema, data=text)) == text, name
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(scenario.plant_config, builder)
    plant.Finalize()
    ApplySimulatorConfig(scenario.simulator_config, Simulator(ConstantVectorSource([0.0])))
    RandomGenerator(scenario.random_seed)


def _check(bases: dict, name: str, changes: list[Change], *, in_file: bool, realtime: str | None = None) -> None:
    """main() on the named scenario with the changes (in --scenario_text, or in the scenario file's entry)."""
    override = {}
    for change in changes:
        override = _merged(override, change.override)
    base = bases[name]
    argv = ["--scenario_name", name, "--scenario_file", base["file"]]
    if in_file:
        path = base["file"].replace(".yaml", ".changed.yaml")
        with open(path, "w") as f:
            yaml.safe_dump({name: _merged(base["entry"], override)}, f)
        argv[-1] = path
    else:
        argv.append(f"--scenario_text={_text(override)}")
    if realtime is not None:
        argv.append(f"--realtime={realtime}")
    outcome, stderr = _main(argv)
    if isinstance(outcome, Scenario):
        _check_accepted(outcome, changed=set(override))
        return
    context = (argv, stderr)
    assert outcome == 2, context
    assert stderr.startswith("hosc-run: error: ") and stderr.count("\n") == 1 and stderr.endswith("\n"), context
    names = [change.name for change in changes] + (["--realtime"] if realtime is not None else [])
    _check_rejection(stderr.removeprefix("hosc-run: error: ").rstrip("\n"), names)


@pytest.mark.parametrize("template", FIELDS)
@settings(max_examples=2)
@given(data=st.data())
def test_every_field_set_to_any_value_is_taken_or_rejected_naming_it(bases, template, data):
    name = data.draw(st.sampled_from(NAMES), label="scenario")
    change = data.draw(_field_change(template, bases[name]["data"], bases.strings), label="change")
    _check(bases, name, [change], in_file=data.draw(st.booleans(), label="in_file"))


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=10)
@given(data=st.data())
def test_several_fields_set_at_once_are_taken_or_rejected_naming_one_of_them(bases, name, data):
    changes = []
    for _ in range(data.draw(st.integers(2, 4), label="count")):
        template = data.draw(st.sampled_from(FIELDS), label="field")
        change = data.draw(_field_change(template, bases[name]["data"], bases.strings), label="change")
        if not any(_overlaps(change.override, other.override) for other in changes):
            changes.append(change)
    _check(bases, name, changes, in_file=data.draw(st.booleans(), label="in_file"))


@settings(max_examples=60)
@given(
    name=st.sampled_from(NAMES),
    change=_structural_change(),
    in_file=st.booleans(),
    realtime=st.one_of(st.none(), st.floats().map(repr)),
)
def test_unknown_keys_configs_that_are_no_mappings_and_any_realtime_rate_are_rejected_naming_them(
    bases, name, change, in_file, realtime
):
    _check(bases, name, [change], in_file=in_file, realtime=realtime)


JUNK = st.one_of(st.text(max_size=40), st.binary(max_size=40).map(lambda junk: junk.decode("latin-1")))


@settings(max_examples=60)
@given(name=st.sampled_from(NAMES), junk=JUNK)
def test_junk_scenario_text_is_rejected_naming_it_or_the_field_it_sets(bases, name, junk):
    try:
        parsed = yaml.safe_load(junk)
    except yaml.YAMLError:
        parsed = None
    keys = [str(key) for key in parsed] if isinstance(parsed, dict) else []
    outcome, stderr = _main(
        ["--scenario_name", name, "--scenario_file", bases[name]["file"], f"--scenario_text={junk}"]
    )
    if isinstance(outcome, Scenario):
        _check_accepted(outcome, changed=set(keys))
        return
    assert outcome == 2 and stderr.startswith("hosc-run: error: ") and stderr.count("\n") == 1, (junk, stderr)
    _check_rejection(stderr.removeprefix("hosc-run: error: ").rstrip("\n"), ["scenario_text", *keys])
