"""Parameters are declared once with descriptors, and the READMEs' tables are generated from those
declarations: the tables in the repository match the code, and a stale one is caught."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from bci_common.paramdoc import main as paramdoc_main, parameter_table, render_readme
from bci_common.parameters import parameter_specs

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_every_readme_table_matches_the_declared_parameters():
    assert paramdoc_main(["--check", "--root", str(REPO_ROOT)]) == 0, \
        "a README's parameter table differs from the code: run python -m bci_common.paramdoc"


def test_a_table_that_drifted_is_caught_and_regenerated(tmp_path, capsys):
    (tmp_path / "src" / "decoder_node").mkdir(parents=True)
    readme = tmp_path / "src" / "decoder_node" / "README.md"
    shutil.copy(REPO_ROOT / "src" / "decoder_node" / "README.md", readme)
    readme.write_text(readme.read_text().replace("| `threads` | integer | `1` |", "| `threads` | integer | `4` |"))
    assert paramdoc_main(["--check", "--root", str(tmp_path)]) == 1
    assert "decoder_node.decoder_node:_PARAMS" in capsys.readouterr().err
    assert paramdoc_main(["--root", str(tmp_path)]) == 0
    assert paramdoc_main(["--check", "--root", str(tmp_path)]) == 0
    assert "| `threads` | integer | `1` |" in readme.read_text()


def test_specs_say_type_and_unit_and_refuse_what_cannot_be_typed():
    specs = parameter_specs({"timeout_s": (0.5, "s to wait"), "lifts": ([], "lifts", {"type": "integer[]"}),
                             "names": (["a", "b"], "names"), "on": (True, "switch")})
    assert [(s.type, s.unit) for s in specs] == [("double", "s"), ("integer[]", ""), ("string[]", ""), ("bool", "")]
    with pytest.raises(ValueError, match="cannot infer a parameter type from the default \\[\\]"):
        parameter_specs({"lifts": ([], "lifts")})
    with pytest.raises(ValueError, match="parameter 'x': expected \\(default, description"):
        parameter_specs({"x": 3})
    table = parameter_table({"rate_hz": (500.0, "Hz, the rate")})
    assert "| `rate_hz` | double | `500.0` | Hz | - | Hz, the rate |" in table
    text = "<!-- parameters: bci_tools.mcap_recorder_node:PARAMS -->\nold\n<!-- end parameters -->"
    assert "`discovery_period_s` | double | `0.5` | s |" in render_readme(text)


def test_ranges_signs_and_choices_are_checked_and_said():
    from bci_common.parameters import check_value, check_values

    params = {"step": (50, "samples between windows", {"range": (1, 250)}),
              "rate_hz": (500.0, "Hz, the rate", {"positive": True}),
              "mode": ("none", "what drives it", {"choices": ("none", "recorded", "robot")}),
              "gains": ([1.0, 2.0], "per axis", {"range": (0.0, None)})}
    specs = {s.name: s for s in parameter_specs(params)}
    assert [specs[n].allowed for n in params] == ["1 to 250", "> 0", "one of: none, recorded, robot", ">= 0"]
    check_values(params, {"step": 250, "rate_hz": 1e-3, "mode": "robot", "gains": [0.0, 3.5]})
    for name, bad, said in (("step", 0, "0 is out of its range \\(1 to 250\\)"), ("rate_hz", 0.0, "0.0 is out of its range \\(> 0\\)"),
                            ("rate_hz", float("nan"), "nan is not a finite number"),
                            ("mode", "sensors", "'sensors' is not one of 'none', 'recorded', 'robot'"),
                            ("gains", [1.0, -1.0], "-1.0 is out of its range \\(>= 0\\)")):
        with pytest.raises(ValueError, match=f"parameter '{name}': {said} for node 'decoder'"):
            check_values(params, {name: bad}, node="decoder")
    with pytest.raises(ValueError, match="unknown parameter stpe for node 'decoder'; its parameters: gains, mode"):
        check_values(params, {"stpe": 3}, node="decoder")
    with pytest.raises(ValueError, match="the default of parameter 'x': 0 is out of its range"):
        parameter_specs({"x": (0, "bad default", {"range": (1, 2)})})
    with pytest.raises(ValueError, match="unknown options \\['min'\\]"):
        parameter_specs({"x": (1, "x", {"min": 0})})
    with pytest.raises(ValueError, match="low bound above its high bound"):
        parameter_specs({"x": (1, "x", {"range": (3, 2)})})
    check_value(specs["mode"], "none")
    table = parameter_table(params)
    assert "| `step` | integer | `50` | - | 1 to 250 | samples between windows |" in table


@pytest.mark.ros
def test_a_declared_range_is_enforced_at_start_and_on_a_later_set(ros_domain):
    import rclpy
    from rclpy.parameter import Parameter

    from bci_common.parameters import declare_parameters

    params = {"step": (50, "samples between windows", {"range": (1, 250)}),
              "period_s": (0.01, "s, the tick", {"positive": True})}
    rclpy.init()
    try:
        node = rclpy.create_node("range_bad", parameter_overrides=[Parameter("step", value=0)])
        with pytest.raises(ValueError, match="parameter 'step' of node 'range_bad': out of its range \\(1 to 250\\)"):
            declare_parameters(node, params)
        node.destroy_node()
        node = rclpy.create_node("range_nan", parameter_overrides=[Parameter("period_s", value=float("nan"))])
        with pytest.raises(ValueError, match="parameter 'period_s': nan is not a finite number for node 'range_nan'"):
            declare_parameters(node, params)
        node.destroy_node()
        node = rclpy.create_node("range_ok")
        assert declare_parameters(node, params) == {"step": 50, "period_s": 0.01}
        d = node.describe_parameter("step")
        assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 250)
        assert d.additional_constraints == "1 to 250"
        assert not node.set_parameters([Parameter("step", value=251)])[0].successful
        assert node.get_parameter("step").value == 50
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.ros
def test_declared_parameters_carry_description_and_type(ros_domain):
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.exceptions import InvalidParameterTypeException
    from rclpy.parameter import Parameter

    from bci_common.parameters import declare_parameters

    rclpy.init()
    try:
        node = rclpy.create_node("param_test")
        values = declare_parameters(node, {"timeout_s": (0.5, "s to wait"), "lifts": ([], "lifts", {"type": "integer[]"}),
                                           "name": ("x", "a name")})
        assert values == {"timeout_s": 0.5, "lifts": [], "name": "x"}
        d = node.describe_parameter("timeout_s")
        assert d.description == "s to wait" and d.type == ParameterType.PARAMETER_DOUBLE
        assert d.additional_constraints == "unit: s"
        try:
            refused = not node.set_parameters([Parameter("timeout_s", Parameter.Type.STRING, "soon")])[0].successful
        except InvalidParameterTypeException:
            refused = True
        assert refused and node.get_parameter("timeout_s").value == 0.5
        node.set_parameters([Parameter("lifts", Parameter.Type.INTEGER_ARRAY, [1, 2])])
        assert list(node.get_parameter("lifts").value) == [1, 2]
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.ros
def test_a_parameter_the_node_does_not_have_is_refused_by_name(ros_domain):
    """rclpy ignores an override the node never declares; a typo (``-p timeout:=2``) must not run the node
    on its default without a word."""
    import rclpy
    from rclpy.parameter import Parameter

    from bci_common.parameters import declare_parameters

    rclpy.init()
    try:
        node = rclpy.create_node("param_typo", parameter_overrides=[Parameter("timeout", value=2.0)])
        with pytest.raises(ValueError, match=r"unknown parameter timeout for node 'param_typo'; its parameters: "
                                             r"name, timeout_s"):
            declare_parameters(node, {"timeout_s": (0.5, "s to wait"), "name": ("x", "a name")})
        node.destroy_node()
        node = rclpy.create_node("param_ok", parameter_overrides=[Parameter("timeout_s", value=2.0)])
        assert declare_parameters(node, {"timeout_s": (0.5, "s to wait")}) == {"timeout_s": 2.0}
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.ros
def test_graph_constants_agree_with_the_messages():
    from bci_interfaces.msg import TrialEvent

    from bci_common import graph

    assert (TrialEvent.TRIAL_START, TrialEvent.LED_ON, TrialEvent.LED_OFF, TrialEvent.TRIAL_END) == \
        (graph.TRIAL_START, graph.LED_ON, graph.LED_OFF, graph.TRIAL_END)
    assert all(not t.startswith("/") for t in graph.TOPICS.values())  # relative: a namespace applies
    assert graph.SIGNAL_TOPICS == {k: graph.TOPICS[k] for k in ("eeg", "emg", "kinematics", "sensors")}


def test_a_core_configuration_is_checked_by_the_same_rules():
    from dataclasses import dataclass

    from bci_common.parameters import check_fields
    from mujoco_sim_node.ik import IKConfig
    from mujoco_sim_node.simulation import SimConfig

    @dataclass
    class Tick:
        period_s: float = 0.01
        gain: float = 0.0
        steps: int = 1

    check_fields(Tick(), positive=("period_s",), non_negative=("gain",), at_least_one=("steps",))
    for bad, said in ((Tick(period_s=0.0), "Tick.period_s: 0.0 is out of its range \\(> 0\\)"),
                      (Tick(gain=float("inf")), "Tick.gain: inf is not a finite number"),
                      (Tick(steps=0), "Tick.steps: 0 is out of its range \\(>= 1\\)"),
                      (Tick(period_s="soon"), "Tick.period_s must be a number, got 'soon'")):
        with pytest.raises(ValueError, match=said):
            check_fields(bad, positive=("period_s",), non_negative=("gain",), at_least_one=("steps",))
    with pytest.raises(ValueError, match="IKConfig.damping: -1.0 is out of its range"):
        IKConfig(damping=-1.0).validate()
    with pytest.raises(ValueError, match="SimConfig.history_s: nan is not a finite number"):
        SimConfig(history_s=float("nan")).validate()
