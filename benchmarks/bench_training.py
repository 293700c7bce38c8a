"""Benchmark: training speed against the machine's own matrix-product limit, in one run.

Run: ``python benchmarks/bench_training.py [--threads N] [--seconds S] [--quick] [--compile]
[--device DEV]``.

It prints these tables, each from measurements of this run only (``--device cuda``: tables (a),
(b), (c) and (f) train on that device and (a)'s limit replays the products there; (b)'s
reference stays on the CPU, as the authors' trainer runs; (d) and (e) are CPU tables):

(a) **Against the matmul limit.** Co-, PCo- and D-MARL at U = 3 and U = 10 on the paper
    scenario (instance seed 0), with the default settings (:class:`rl.config.DQNConfig`: 1/16
    gradient step per frame and Double DQN at the paper's budget) and with the defaults before
    the learner-settings study (1/64 step per frame, plain targets), learning on: training frames/s, and the model's achieved GFLOP/s beside the
    limit of its own matrix products. FLOPs are counted by
    :class:`torch.utils.flop_counter.FlopCounterMode` over one whole batch of episodes of the
    trainer (acting and learning): matrix products only, two per multiply-add; elementwise
    work (ReLU, Adam, masking, the simulator) counts nothing but costs time. The limit is the
    same list of matrix products, same shapes, same strides, same order, recorded from that
    batch and replayed back to back on preallocated operands: the rate this CPU reaches on
    exactly the products the model needs. "% of limit" = achieved / limit.
(b) **Same work as the authors' trainer.** Their setting (10 x 10 grid, 40 devices, 10
    clusters, U = 2, T = 100, A_max = 100) and settings (PCo-MARL, networks 256-256, batch 32,
    one gradient step per UAV network per frame, soft target updates at tau = 1e-3): this
    trainer against :mod:`reference_trainer` (one episode at a time, the networks called agent
    by agent, one optimiser each), frames/s of both. Same frames, same gradient steps of the
    same networks on the same batch size; what differs is how: B = 64 episodes played in
    parallel and every network in one stack.
(c) **Seeds in one process.** S = 3 seeds trained as one stack of 3 U networks against the
    same three seeds trained one after another (each alone for the same time budget), at the
    default settings, U = 10: frames/s of all seeds together, and the batch's % of its limit.

(d) **The compiled gradient step** (``TrainConfig.compile``) against the eager one: the same
    updates on the same batches in interleaved blocks, CPU ms per update; "first block s" is
    the wall time of the compiled learner's first block, compiling included (torch caches
    compiled code on disk, so a second run of the benchmark compiles faster).

(e) **Denormals flushed** (``TrainConfig.flush_denormals``, on by default, :mod:`rl.denormals`)
    against not flushed: two copies of one warmed-up trainer play the same number of
    batches, each under its own setting from the end of the warm-up, in interleaved blocks
    (same frames, same gradient steps of the same networks;
    the copies' numbers drift apart where a denormal was flushed), process CPU s per batch,
    one thread (the flag is per thread: worker threads keep the one they started with).

(f) **Frames on the device.** The same trainer with the numpy simulator (frames on the host:
    observations up, actions down, every frame) and with the torch simulator on the trainer's
    device (``TrainConfig.simulator``): the two train the same run bit for bit, so this is the
    same work; training frames/s, interleaved spells, U = 10, defaults. On the CPU it shows what
    the torch path costs there; on a GPU whether keeping the frames on it pays.

Every table runs with denormals flushed, as training does, except where (b) and (e) say.
Timing starts after the replay holds ``learning_starts`` frames; each rate is the best of
the repeats. Run it on a quiet machine: two heavy processes halve each other's speed.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from aoi_opt import Scenario, make_instance
from rl.config import EPS_END, PAPER_LR, DQNConfig, TrainConfig
from rl.denormals import denormals_flushed, flush_denormals_for_new_threads
from rl.trainer import Trainer

SCHEMES = ("co-marl", "pco-marl", "d-marl")
#: The defaults before the learner-settings study: 1/64 step per frame, plain DQN targets.
OLD_DEFAULTS = DQNConfig(updates_per_frame=1 / 64, double=False)
# Every overload, the out= ones included (a product written into a given buffer is a product).
_MATMULS = {
    getattr(getattr(torch.ops.aten, name), overload)
    for name in ("bmm", "baddbmm", "addmm", "mm")
    for overload in ("default", "out")
}


class _Operand(tuple):
    """A recorded tensor operand: ``(shape, stride)``."""


class _MatmulRecorder(TorchDispatchMode):
    """Records every matrix product run under it: the op and each tensor's shape and strides."""

    def __init__(self):
        super().__init__()
        self.calls: list[tuple] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in _MATMULS:
            self.calls.append(
                (func, tuple(_spec(a) for a in args), {k: _spec(v) for k, v in kwargs.items()})
            )
        return func(*args, **kwargs)


def _spec(a):
    """A tensor argument as its ``(shape, stride)``; anything else as it is."""
    return _Operand((tuple(a.shape), tuple(a.stride()))) if isinstance(a, torch.Tensor) else a


def _operand(shape, stride, device) -> torch.Tensor:
    """A random tensor of ``shape`` and ``stride`` (a stride of 0, an expanded operand, too)."""
    size = 1 + sum((n - 1) * st for n, st in zip(shape, stride, strict=True) if n > 0)
    return torch.empty(size, device=device).uniform_(-1, 1).as_strided(shape, stride)


def _sync(device: torch.device) -> None:
    """Wait for the device's queued work (a GPU's kernels run after the host returns)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_limit_seconds(calls: list[tuple], device: torch.device, repeats: int = 5) -> float:
    """Best time of replaying ``calls`` back to back on preallocated operands on ``device``."""
    cache: dict[tuple, torch.Tensor] = {}

    def real(a, role: str = "in"):
        """The preallocated tensor of a recorded operand (outputs apart from inputs, so that
        no product writes into its own operand)."""
        if not isinstance(a, _Operand):
            return a
        if (role, a) not in cache:
            cache[role, a] = _operand(*a, device)
        return cache[role, a]

    prepared = [
        (func, [real(a) for a in args], {k: real(v, "out") for k, v in kwargs.items()})
        for func, args, kwargs in calls
    ]

    def replay():
        for func, args, kwargs in prepared:
            func(*args, **kwargs)

    replay()  # warm-up
    _sync(device)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        replay()
        _sync(device)
        best = min(best, time.perf_counter() - start)
    return best


def _warm(trainer: Trainer) -> None:
    """Play until learning has started, then one batch more."""
    envs = trainer.config.envs
    while len(trainer.replay) < trainer.dqn.learning_starts:
        trainer.play_batch(envs)
    trainer.play_batch(envs)


def training_rate(trainer: Trainer, budget_s: float, repeats: int = 2) -> float:
    """Training frames/s (all seeds together), best of ``repeats`` spells of ``budget_s``."""
    envs = trainer.config.envs
    seeds = len(trainer.seeds)
    best = 0.0
    for _ in range(repeats):
        _sync(trainer.device)
        frames0, start = trainer.frames, time.perf_counter()
        while time.perf_counter() - start < budget_s:
            trainer.play_batch(envs)
        _sync(trainer.device)
        best = max(best, seeds * (trainer.frames - frames0) / (time.perf_counter() - start))
    return best


def flops_and_limit(trainer: Trainer) -> tuple[float, float]:
    """FLOPs of one batch of episodes (all seeds) and the limit time of its matrix products."""
    counter = FlopCounterMode(display=False)
    recorder = _MatmulRecorder()
    with counter, recorder:
        trainer.play_batch(trainer.config.envs)
    return float(counter.get_total_flops()), matmul_limit_seconds(recorder.calls, trainer.device)


def measure(make: Callable[[], Trainer], budget_s: float) -> dict:
    """Frames/s, achieved GFLOP/s, limit GFLOP/s and their ratio for one trainer setting."""
    trainer = make()
    _warm(trainer)
    # The rate first: a batch run under the counting modes leaves the process slower after.
    rate = training_rate(trainer, budget_s)
    flops, limit_s = flops_and_limit(trainer)
    frames_per_batch = len(trainer.seeds) * trainer.config.envs * trainer.sim.horizon
    achieved = flops * rate / frames_per_batch
    limit = flops / limit_s
    return {
        "frames_per_s": rate,
        "gflops": achieved / 1e9,
        "limit_gflops": limit / 1e9,
        "percent": 100 * achieved / limit,
    }


def paper_trainer(
    instance,
    scheme: str,
    dqn: DQNConfig,
    seeds=None,
    compile=False,
    device: str = "cpu",
    simulator: str = "auto",
) -> Trainer:
    """A trainer of the paper's budget (100 000 episodes: its budget-following settings)."""
    config = TrainConfig(
        scheme=scheme, episodes=100_000, compile=compile, device=device, simulator=simulator
    )
    return Trainer(instance, config, dqn, seeds=seeds)


def table_limit(budget_s: float, uavs: tuple[int, ...], compile=False, device="cpu") -> None:
    settings = {
        "defaults": DQNConfig(),
        "1/64 (old)": OLD_DEFAULTS,
    }
    print(
        f"\n(a) Against the matmul limit (paper scenario, instance seed 0, B = 64, batch 128, {device})"
    )
    head = f"{'scheme':<9} {'U':>3} {'settings':<14} {'frames/s':>9} {'GFLOP/s':>8} {'limit':>8} {'% of limit':>10} {'100k episodes':>13}"
    print(head)
    print("-" * len(head))
    for u in uavs:
        instance = make_instance(Scenario.preset("paper", uavs=u), seed=0)
        for scheme in SCHEMES:
            for name, dqn in settings.items():
                m = measure(
                    lambda i=instance, s=scheme, d=dqn: paper_trainer(
                        i, s, d, compile=compile, device=device
                    ),
                    budget_s,
                )
                minutes = 100_000 * instance.scenario.horizon / m["frames_per_s"] / 60
                print(
                    f"{scheme:<9} {u:>3} {name:<14} {m['frames_per_s']:>9,.0f} {m['gflops']:>8.1f} "
                    f"{m['limit_gflops']:>8.1f} {m['percent']:>9.0f}% {minutes:>9.1f} min",
                    flush=True,
                )


def authors_setting():
    """The authors' published setting: 10 x 10, 40 devices, 10 clusters, U = 2, T = 100."""
    # D_c = 4 devices per cluster (C = 10): R_T = 4 M v_u / L_c in full duplex.
    scenario = Scenario.preset(
        "paper",
        grid_x=10,
        grid_y=10,
        devices=40,
        uavs=2,
        horizon=100,
        a_max=100,
        rate=4 * 5e6 * 25 / 100,
    )
    return make_instance(scenario, seed=0)


def authors_dqn() -> DQNConfig:
    """The authors' trainer settings: 256-256, batch 32, one step per UAV network per frame,
    soft targets at 1e-3, plain DQN targets, the paper's step size."""
    return DQNConfig(
        hidden=(256, 256),
        batch_size=32,
        updates_per_frame=1.0,
        target_update="soft",
        tau=1e-3,
        learning_starts=32,
        double=False,  # their targets: plain DQN
        lr=PAPER_LR,  # both trainers the same step size (ours would take it from the budget)
        replay_size=100_000,  # both the same replay (the reference cannot take it from the budget)
        lr_decay_to=1.0,  # and a constant step, the only one the reference has
        eps_end=EPS_END,  # and the same floor (ours would take it from the budget)
    )


def table_same_work(budget_s: float, reference_frames: int, compile=False, device="cpu") -> None:
    from reference_trainer import ReferenceTrainer

    instance = authors_setting()
    s = instance.scenario
    dqn = authors_dqn()
    print(
        f"\n(b) Same work as the authors' trainer: {s.grid_x} x {s.grid_y} grid, D = {s.devices}, "
        f"C = {s.n_clusters}, U = {s.uavs}, T = {s.horizon}, A_max = {s.a_max}; PCo-MARL, 256-256, "
        "batch 32, one gradient step per UAV network per frame, soft targets 1e-3"
        f"; this trainer on {device}, the reference on the CPU"
    )
    trainer = paper_trainer(instance, "pco-marl", dqn, compile=compile, device=device)
    _warm(trainer)
    fast = training_rate(trainer, budget_s)
    ref = ReferenceTrainer(instance, "pco-marl", dqn, seed=0, total_frames=100_000 * s.horizon)
    ref.train_frames(dqn.batch_size)
    slow = max(ref.train_frames(reference_frames) for _ in range(2))
    with denormals_flushed(False):  # the reference as the authors run it (this thread's flag)
        slow_unflushed = max(ref.train_frames(reference_frames) for _ in range(2))
    head = (
        f"{'this trainer frames/s':>22} {'reference frames/s':>19} {'same-work ratio':>16}"
        f" {'reference unflushed':>20} {'ratio to it':>12}"
    )
    print(head)
    print("-" * len(head))
    print(
        f"{fast:>22,.0f} {slow:>19,.0f} {fast / slow:>16.1f} {slow_unflushed:>20,.0f}"
        f" {fast / slow_unflushed:>12.1f}",
        flush=True,
    )


def table_seeds(budget_s: float, seeds: tuple[int, ...], compile=False, device="cpu") -> None:
    instance = make_instance(Scenario.preset("paper", uavs=10), seed=0)
    dqn = DQNConfig()
    print(
        f"\n(c) {len(seeds)} seeds in one process against {len(seeds)} runs one after another "
        f"(defaults, U = 10, {device}; frames/s of all seeds together)"
    )
    head = f"{'scheme':<9} {'sequential frames/s':>20} {'batched frames/s':>17} {'ratio':>6} {'batched % of limit':>19}"
    print(head)
    print("-" * len(head))
    for scheme in ("co-marl", "pco-marl"):
        times = []
        for seed in seeds:  # each seed alone: the same budget of frames/s
            trainer = paper_trainer(
                instance, scheme, dqn, seeds=(seed,), compile=compile, device=device
            )
            _warm(trainer)
            times.append(1.0 / training_rate(trainer, budget_s))
        sequential = len(seeds) / sum(times)
        m = measure(
            lambda s=scheme: paper_trainer(
                instance, s, dqn, seeds=seeds, compile=compile, device=device
            ),
            budget_s,
        )
        print(
            f"{scheme:<9} {sequential:>20,.0f} {m['frames_per_s']:>17,.0f} "
            f"{m['frames_per_s'] / sequential:>6.2f} {m['percent']:>18.0f}%",
            flush=True,
        )


def _update_cpu_ms(learner, batches, encode, offset) -> float:
    """Process CPU ms per gradient step of ``learner`` over ``batches``."""
    start = time.process_time()
    for b in batches:
        learner.update(b, encode, offset)
    return 1e3 * (time.process_time() - start) / len(batches)


def table_compiled_step(rounds: int) -> None:
    """(d) The gradient step compiled against eager: the same updates on the same batches,
    in interleaved blocks (so that a shared machine slows both alike), process CPU ms per
    update, best and median over the blocks."""
    print(
        "\n(d) Compiled gradient step against eager (paper scenario, U = 10, batch 128, CPU ms per update)"
    )
    head = f"{'scheme':<9} {'settings':<14} {'eager best':>10} {'eager median':>12} {'compiled best':>13} {'compiled median':>15} {'first block s':>13}"
    print(head)
    print("-" * len(head))
    instance = make_instance(Scenario.preset("paper", uavs=10), seed=0)
    for scheme, (name, dqn) in (
        ("co-marl", ("defaults", DQNConfig())),
        ("pco-marl", ("defaults", DQNConfig())),
    ):
        trainer = paper_trainer(instance, scheme, dqn)
        _warm(trainer)
        eager = trainer.learner
        compiled = copy.deepcopy(eager)
        compiled.compile, compiled._step = True, None
        rng = np.random.default_rng(0)
        batches = [trainer.replay.sample(trainer.dqn.batch_size, rng) for _ in range(20)]
        work = (batches, trainer.scheme.encode, trainer.reward_mean)
        _update_cpu_ms(eager, *work)
        start = time.perf_counter()
        _update_cpu_ms(compiled, *work)  # the first call compiles
        compile_s = time.perf_counter() - start
        times = {"eager": [], "compiled": []}
        for _ in range(rounds):
            times["eager"].append(_update_cpu_ms(eager, *work))
            times["compiled"].append(_update_cpu_ms(compiled, *work))
        e, c = times["eager"], times["compiled"]
        print(
            f"{scheme:<9} {name:<14} {min(e):>10.2f} {statistics.median(e):>12.2f} "
            f"{min(c):>13.2f} {statistics.median(c):>15.2f} {compile_s:>13.1f}",
            flush=True,
        )


def _batch_cpu_s(trainer: Trainer, batches: int) -> float:
    """Process CPU seconds per batch of ``batches`` training batches of ``trainer``."""
    start = time.process_time()
    for _ in range(batches):
        trainer.play_batch(trainer.config.envs)
    return (time.process_time() - start) / batches


def table_denormals(rounds: int, batches: int, warm: int) -> None:
    """(e) Denormals flushed against not: two copies of one warmed-up trainer, the same
    number of batches in interleaved blocks, one thread."""
    print("\n(e) Denormals flushed against not (one thread, CPU s per batch of 64 episodes)")
    head = f"{'setting':<34} {'flushed best':>12} {'unflushed best':>14} {'speed-up':>9}"
    print(head)
    print("-" * len(head))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    paper10 = make_instance(Scenario.preset("paper", uavs=10), seed=0)
    cases = [
        ("authors' setting, pco-marl", authors_setting(), "pco-marl", authors_dqn()),
        ("paper U = 10, co-marl, defaults", paper10, "co-marl", DQNConfig()),
        ("paper U = 10, pco-marl, defaults", paper10, "pco-marl", DQNConfig()),
    ]
    for name, instance, scheme, dqn in cases:
        flushed = paper_trainer(instance, scheme, dqn)
        _warm(flushed)
        unflushed = copy.deepcopy(flushed)
        unflushed.config = unflushed.config.replace(flush_denormals=False)
        # Each copy under its own setting for a while: denormals build up only after Adam's
        # moments of idle weights have decayed for hundreds of steps.
        _batch_cpu_s(flushed, warm)
        _batch_cpu_s(unflushed, warm)
        on, off = [], []
        for _ in range(rounds):
            on.append(_batch_cpu_s(flushed, batches))
            off.append(_batch_cpu_s(unflushed, batches))
        print(
            f"{name:<34} {min(on):>12.3f} {min(off):>14.3f} {min(off) / min(on):>8.2f}x", flush=True
        )
    torch.set_num_threads(threads)


def table_simulators(budget_s: float, rounds: int, device="cpu") -> None:
    """(f) The numpy simulator against the torch one on the trainer's device: one trainer
    each, the same run, interleaved spells, best frames/s of each."""
    print(
        f"\n(f) Frames on the device: numpy simulator against torch on {device} (defaults, U = 10)"
    )
    head = f"{'scheme':<9} {'numpy frames/s':>15} {'torch frames/s':>15} {'torch / numpy':>14}"
    print(head)
    print("-" * len(head))
    instance = make_instance(Scenario.preset("paper", uavs=10), seed=0)
    for scheme in ("co-marl", "pco-marl"):
        trainers = {
            sim: paper_trainer(instance, scheme, DQNConfig(), device=device, simulator=sim)
            for sim in ("numpy", "torch")
        }
        for trainer in trainers.values():
            _warm(trainer)
        best = {sim: 0.0 for sim in trainers}
        for _ in range(rounds):
            for sim, trainer in trainers.items():
                best[sim] = max(best[sim], training_rate(trainer, budget_s, repeats=1))
        print(
            f"{scheme:<9} {best['numpy']:>15,.0f} {best['torch']:>15,.0f} "
            f"{best['torch'] / best['numpy']:>14.2f}",
            flush=True,
        )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short budgets (smoke run)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    parser.add_argument("--seconds", type=float, default=None, help="timing spell per setting")
    parser.add_argument(
        "--tables",
        default="abcdef",
        help="which tables to print, e.g. 'a' or 'bd' (default: abcdef)",
    )
    parser.add_argument(
        "--device", default="cpu", help="torch device of tables a, b, c, f (default: cpu)"
    )
    parser.add_argument(
        "--compile", action="store_true", help="compile the gradient step (TrainConfig.compile)"
    )
    args = parser.parse_args(argv)
    compile = args.compile
    flush_denormals_for_new_threads()  # as training does, before torch starts its threads
    torch.set_num_threads(args.threads)
    budget = args.seconds if args.seconds is not None else (2.0 if args.quick else 10.0)
    print(
        f"torch {torch.__version__}, {args.threads} thread(s), timing spells of {budget:g} s, "
        f"compiled step: {'on' if args.compile else 'off (the default)'}, device {args.device}"
    )
    dev = args.device
    if "a" in args.tables:
        table_limit(budget, (3, 10), compile, dev)
    if "b" in args.tables:
        table_same_work(budget, 200 if args.quick else 1000, compile, dev)
    if "c" in args.tables:
        table_seeds(budget, (0, 1, 2), compile, dev)
    if "d" in args.tables:
        table_compiled_step(3 if args.quick else 15)
    if "e" in args.tables:
        table_denormals(1 if args.quick else 3, 1, 2 if args.quick else 6)
    if "f" in args.tables:
        table_simulators(budget, 1 if args.quick else 3, dev)


if __name__ == "__main__":
    main()
