"""The report's task table prints every lift, one that passed without a physics step included."""
from __future__ import annotations


def test_a_lift_that_passed_without_physics_is_reported_not_a_crash():
    # at 100x a lift can pass between two physics steps: its physics fraction is unknown (None)
    from pipeline.report import format_task_table

    task = dict(rates=dict(n_lifts=2, n_simulated=0), source="copilot/target",
                lifts=[dict(key=[1, 3, 1], simulated=False, physics_fraction=0.55),
                       dict(key=[1, 3, 2], simulated=False, physics_fraction=None)])
    lines = format_task_table(task)
    assert "    lift 1/3/1     not simulated (physics 55 %)" in lines
    assert "    lift 1/3/2     not simulated (physics n/a %)" in lines
