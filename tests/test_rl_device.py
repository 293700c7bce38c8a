"""Training on a device: refused where this machine lacks it, and the frames stepped by the
torch simulator on the learner's device (a GPU's path) train the very run the numpy simulator
trains."""

from __future__ import annotations

import pytest
import rl_setup
import torch

from aoi_opt.simulator import SwarmSimulator
from aoi_opt.torch_simulator import TorchSwarmSimulator
from rl.config import TrainConfig
from rl.errors import RLConfigError
from rl.trainer import Trainer

DQN = rl_setup.DQN.replace(double=True)
_cfg = rl_setup.train_config


@pytest.fixture(scope="module")
def inst():
    return rl_setup.small_instance()


def test_an_unavailable_device_is_refused_with_one_line(inst):
    with pytest.raises(RLConfigError, match="device"):
        TrainConfig(device="gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(RLConfigError, match="CUDA is not available"):
            Trainer(inst, _cfg("pco-marl", device="cuda"), DQN)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("scheme", ["co-marl", "pco-marl"])
def test_training_on_cuda_follows_the_cpu_run(scheme, inst, tmp_path):
    cpu = Trainer(inst, _cfg(scheme), DQN)
    cpu.train(progress=False, evaluate=False)
    gpu = Trainer(inst, _cfg(scheme, device="cuda", out_dir=str(tmp_path / "g")), DQN)
    gpu.train(progress=False, evaluate=False)
    assert isinstance(gpu.sim, TorchSwarmSimulator)  # every frame on the device
    assert gpu.learner.updates == cpu.learner.updates
    # Same draws, same replay actions until float rounding makes a greedy choice differ.
    first = gpu.replay.action[:, :60].cpu()
    assert torch.equal(first, cpu.replay.action[:, :60])
    # A GPU checkpoint loads on the CPU.
    assert Trainer.resume(tmp_path / "g", device="cpu").episodes_done == 24


@pytest.mark.parametrize(
    "scheme, seeds", [("co-marl", None), ("pco-marl", None), ("d-marl", (3, 4)), ("c-rl", None)]
)
def test_the_torch_simulator_trains_the_run_of_the_numpy_simulator(scheme, seeds, inst):
    """On the CPU here (on a GPU the same code keeps every frame on the device): the same
    exploration draws, actions, rewards, replay and networks, bit for bit."""
    runs = {}
    for simulator in ("numpy", "torch"):
        trainer = Trainer(inst, _cfg(scheme, simulator=simulator), DQN, seeds=seeds)
        runs[simulator] = (trainer, trainer.train(progress=False, evaluate=False))
    (host, host_result), (device, device_result) = runs["numpy"], runs["torch"]
    assert isinstance(host.sim, SwarmSimulator) and isinstance(device.sim, TorchSwarmSimulator)
    assert host.learner.updates == device.learner.updates > 0
    for name in ("pairs", "action", "reward", "next_legal", "done"):
        assert torch.equal(getattr(host.replay, name), getattr(device.replay, name)), name
    pairs = zip(host.learner.online.parameters(), device.learner.online.parameters(), strict=True)
    assert all(torch.equal(a, b) for a, b in pairs)
    for a, b in zip(host_result.runs, device_result.runs, strict=True):
        # P1 and AoI sums of the two simulators may differ in the last bits (rtol).
        assert [r["train_objective"] for r in a.rows] == pytest.approx(
            [r["train_objective"] for r in b.rows], rel=1e-12
        )


def test_the_simulator_follows_the_device_unless_named(inst):
    assert isinstance(Trainer(inst, _cfg("pco-marl"), DQN).sim, SwarmSimulator)
    torch_sim = Trainer(inst, _cfg("pco-marl", simulator="torch"), DQN).sim
    assert isinstance(torch_sim, TorchSwarmSimulator) and torch_sim.dtype == torch.float64
    with pytest.raises(RLConfigError, match="simulator"):
        TrainConfig(simulator="jax")
