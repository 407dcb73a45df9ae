"""What crashed on torch's CUDA build: MuJoCo imported as the simulator does, then torch training.

With ``MUJOCO_GL=osmesa`` and triton installed, a torch optimiser after ``import mujoco`` died with a
segmentation fault (see ``mujoco_sim_node.offscreen_gl``). Runs in a fresh interpreter of the project's
environment, so the order of imports is exactly a user's script's; passes with either torch build.
"""
from __future__ import annotations

import os
import subprocess
import sys

SCRIPT = r"""
import mujoco_sim_node.simulation as simulation          # imports mujoco, as the simulator node does
from mujoco_sim_node import offscreen_gl
from mujoco_sim_node.workspace import WorkspaceMap
import numpy as np
sim = simulation.PandaSimulation(WorkspaceMap.fit(np.array([[0.0, 0.3, 0.1], [0.3, 0.6, 0.3]])))
sim.step(10)

import torch
lin = torch.nn.Linear(4, 2)
opt = torch.optim.Adam(lin.parameters(), lr=1e-3)      # torch.optim -> torch._dynamo -> triton, if installed
lin(torch.ones(3, 4)).pow(2).sum().backward()
opt.step()

from bci_learning.models import DEFAULT_MODEL, build_model, model_config
torch.manual_seed(0)
model = build_model(**model_config(DEFAULT_MODEL))      # the default decoder's architecture
opt = torch.optim.Adam(model.parameters(), lr=1e-3)
x, y = torch.randn(16, 32, 250), torch.randn(16, 6)
losses = []
for _ in range(2):
    opt.zero_grad()
    loss = torch.nn.functional.mse_loss(model(x, None), y)
    loss.backward()
    opt.step()
    losses.append(float(loss))
assert all(l == l for l in losses), losses
print("trained", torch.__version__, "cuda" if torch.version.cuda else "cpu", offscreen_gl.status, losses)
"""


def test_torch_optimiser_and_decoder_training_after_mujoco_import():
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa", PYTHONUNBUFFERED="1")
    p = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, (
        f"the process died with exit code {p.returncode} (-11 is a segmentation fault)\n"
        f"stdout:\n{p.stdout[-2000:]}\nstderr:\n{p.stderr[-4000:]}")
    assert "trained" in p.stdout, p.stdout
