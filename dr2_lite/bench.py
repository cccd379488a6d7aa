"""``python -m dr2_lite bench``: how fast every part of the pipeline runs on this machine, in one run.

Machines are noisy, so every timed setting is also given relative to a reference measured in the same
run: update speeds relative to the plain DrQ-v2-style update in ``dr2_lite/reference_update.py``
at the same batch (``update_ratio``), DR2 variants relative to their base agent (``dr2_cost_ratio`` =
base updates/s / variant updates/s, i.e. how many base updates one DR2 update costs). Beside every rate
the report keeps the raw measurement it came from (``timing``: calls and seconds; ``flop_per_update``),
so that every rate and ratio in it can be recomputed (``tests/test_bench.py`` does).

Measured: updates/s of every DMC agent with and without DR2 (``meta_every`` 1 and 4, each
``meta_mode``, both ``meta_scope``\\ s) at the CPU preset's batch (128) and the paper's (512); env
steps/s per task (render included) and Atari agent steps/s; where a training iteration's time goes
(env step, replay sampling, augmentation, update); achieved GFLOP/s of the update against a dense
matmul measured in the same run; peak resident memory of a 100k-env-step DMC replay and a
100k-agent-step Atari replay. ``--quick`` runs a reduced set in under a minute. What the updates are timed
on (stand-in envs, the agents built on them, filled replay buffers) is ``bench_inputs.py``.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from .agents import AGENTS
from .augment import augment
from .bench_inputs import CPU, bench_replays, build_agent
from .device import describe, on_device, resolve_device
from .envs import TASKS, make_env
from .perf import tune_allocator
from .runfolder import cpu_name

DR2_SETTINGS = {  # row name -> (variant, DR2Config overrides), as ``train --dr2... --dr2-set`` would give them
    "base": ("base", {}),
    "dr2": ("dr2", {}),
    "dr2 meta_every=4": ("dr2", {"meta_every": 4}),
    "dr2 first_order": ("dr2", {"meta_mode": "first_order"}),
    "dr2 finite_difference": ("dr2", {"meta_mode": "finite_difference"}),
    "dr2 meta_scope=all": ("dr2", {"meta_scope": "all"}),
    "dr2_no_mask (RR only)": ("dr2_no_mask", {}),
    "dr2 beta_mode=absolute": ("dr2", {"beta_mode": "absolute"}),  # the default before issue 55
}


@dataclass(frozen=True)
class Timing:
    """``calls`` calls that took ``seconds`` in all: the raw measurement the report keeps beside every rate."""

    calls: int
    seconds: float

    @property
    def per_s(self) -> float:
        return self.calls / self.seconds

    def record(self) -> dict:
        return {"calls": self.calls, "seconds": self.seconds}


def _time(fn, n: int, warmup: int = 2, device: torch.device = CPU) -> Timing:
    """``n`` calls of ``fn`` timed after ``warmup`` untimed ones (on a GPU, timed up to the end of the work
    they queued)."""
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else (lambda: None)
    for _ in range(warmup):
        fn()
    sync()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    sync()
    return Timing(n, time.perf_counter() - start)


def _flops(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def matmul_peak(n: int = 2048, reps: int = 5, device: torch.device = CPU) -> tuple[float, Timing]:
    """(GFLOP/s, timing of ``reps`` products) of a dense fp32 ``n x n`` matmul on ``device``: the practical
    peak the update is compared with (``2 n^3`` FLOPs a product)."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    timing = _time(lambda: a @ b, reps, device=device)
    return 2 * n ** 3 * timing.per_s / 1e9, timing


def reference_speed(batch: int, n: int, device: torch.device = CPU) -> tuple[Timing, int]:
    """(timing of ``n`` updates, FLOPs per update) of the plain reference update on ``device``."""
    from . import reference_update as ref

    torch.manual_seed(0)
    model, data = ref.ReferenceSAC().to(device), [t.to(device) for t in ref.random_batch(batch)]
    return _time(lambda: model.update(*data), n, device=device), _flops(lambda: model.update(*data))


def agent_speed(name: str, variant: str, batch: int, replays: dict, n: int, device: torch.device = CPU,
                dr2_args: dict | None = None, **agent_args) -> tuple[Timing, int]:
    """(timing of ``n`` updates, FLOPs per update) of agent ``name`` in ``variant`` on ``device`` (the replay
    stays on the host, as in training). ``replays`` maps a render size (DMC) or ``"atari"`` to a filled
    buffer (:func:`dr2_lite.bench_inputs.bench_replays`)."""
    agent = build_agent(name, variant, batch, device, dr2_args=dr2_args, **agent_args)
    replay = on_device(replays["atari" if AGENTS[name].kind == "discrete" else agent.cfg.render_size], device)
    step = iter(range(10 ** 9))
    update = lambda: agent.update(replay, batch, env_step=60_000 + next(step))  # noqa: E731 (after PlayVirtual's warm-up)
    return _time(update, n, device=device), _flops(update)


def update_row(timing: Timing, flops: int, base: Timing | None = None) -> dict:
    """A report row of updates: the rate, FLOPs and achieved GFLOP/s with the raw timing they come from;
    ``dr2_cost_ratio`` (``base`` updates/s over these) for a DR2 row, ``base`` being its base agent's."""
    rate = timing.per_s
    row = {"updates_per_s": round(rate, 3), "gflop_per_update": round(flops / 1e9, 2),
           "achieved_gflops": round(rate * flops / 1e9, 1), "timing": timing.record(), "flop_per_update": flops}
    if base is not None:
        row["dr2_cost_ratio"] = round(base.per_s / rate, 3)
    return row


def compile_speed(batch: int, n: int) -> dict:
    """``sac`` base updates/s eager vs with ``torch.compile`` on the conv stacks (online and target
    encoder), the part that holds ~all the FLOPs; compilation time excluded, then reported."""
    replays = bench_replays()
    eager, _ = agent_speed("sac", "base", batch, replays, n)
    agent = build_agent("sac", "base", batch)
    try:
        for enc in (agent.encoder, agent.target_encoder):
            enc.conv_maps = torch.compile(enc.conv_maps)
        replay = replays[84]
        start = time.perf_counter()
        for _ in range(2):  # forward with and without grad, and the backward: every graph compiles here
            agent.update(replay, batch, env_step=60_000)
        compile_s = time.perf_counter() - start
        compiled = _time(lambda: agent.update(replay, batch, env_step=60_000), n, warmup=1)
    except Exception as exc:  # no C++ compiler, unsupported op: report instead of failing the bench
        return {"batch": batch, "eager_updates_per_s": round(eager.per_s, 3), "eager_timing": eager.record(),
                "error": f"{type(exc).__name__}: {exc}"[:300]}
    return {"batch": batch, "eager_updates_per_s": round(eager.per_s, 3),
            "compiled_updates_per_s": round(compiled.per_s, 3), "compile_speedup": round(compiled.per_s / eager.per_s, 3),
            "compile_s": round(compile_s, 1), "eager_timing": eager.record(), "compiled_timing": compiled.record()}


_ALLOCATOR_SNIPPET = """
import sys, torch
from dr2_lite.bench import reference_speed
from dr2_lite.perf import tune_allocator
if sys.argv[1] == "on":
    tune_allocator()
torch.set_num_threads(int(sys.argv[3]))
print(reference_speed(int(sys.argv[2]), 5)[0].per_s)
"""


def allocator_effect(batch: int, threads: int, rounds: int = 2) -> dict:
    """The reference update in fresh processes with and without :func:`perf.tune_allocator`
    (alternating, ``rounds`` each): the allocator settings' own effect, which in-process rows cannot
    show (they are process-wide and cannot be undone)."""
    rates = {"off": [], "on": []}
    for _ in range(rounds):
        for mode in ("off", "on"):
            out = subprocess.run([sys.executable, "-c", _ALLOCATOR_SNIPPET, mode, str(batch), str(threads)],
                                 capture_output=True, text=True, check=True)
            rates[mode].append(float(out.stdout.strip().splitlines()[-1]))
    off, on = float(np.mean(rates["off"])), float(np.mean(rates["on"]))
    return {"batch": batch, "reference_updates_per_s_default_malloc": round(off, 3),
            "reference_updates_per_s_tuned_malloc": round(on, 3), "allocator_speedup": round(on / off, 3),
            "reference_updates_per_s_per_process": rates}


def agent_steps_timing(env, agent_steps: int) -> Timing:
    """``agent_steps`` steps of ``env`` alone with uniform random actions, timed (render included)."""
    env.reset()
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(agent_steps):
        _, _, terminated, truncated, _ = env.step(env.random_action(rng))
        if terminated or truncated:
            env.reset()
    return Timing(agent_steps, time.perf_counter() - start)


def env_speed(task: str, agent_steps: int) -> tuple[Timing, int]:
    """(timing of ``agent_steps`` agent steps, action repeat) of a DMC task, render included: env steps/s
    is ``timing.per_s * action_repeat``."""
    env = make_env(task, seed=0)
    try:
        return agent_steps_timing(env, agent_steps), env.action_repeat
    finally:
        env.close()


def iteration_breakdown(task: str, agent: str, batch: int, replays: dict, n: int) -> dict:
    """Seconds per training iteration (1 agent step + 1 update) spent in each part, and fractions, with the
    timings they come from (``augmentation``: two calls an iteration, obs and next_obs)."""
    timings = {"env_agent_step": env_speed(task, max(n, 10))[0]}
    cfg = AGENTS[agent].config(batch_size=batch)
    replay = replays[cfg.render_size]
    timings["replay_sample"] = _time(lambda: replay.sample(batch), n)
    batch_obs = replay.sample(batch)["obs"]
    timings["augmentation"] = _time(lambda: augment(batch_obs, cfg.augmentation), n)
    timings["update"] = agent_speed(agent, "base", batch, replays, n)[0]
    sample, aug = 1.0 / timings["replay_sample"].per_s, 2.0 / timings["augmentation"].per_s
    parts = {"env_step": 1.0 / timings["env_agent_step"].per_s, "replay_sample": sample, "augmentation": aug,
             "update_rest": max(1.0 / timings["update"].per_s - sample - aug, 0.0)}
    total = sum(parts.values())
    return {"seconds": {k: round(v, 5) for k, v in parts.items()},
            "fraction": {k: round(v / total, 3) for k, v in parts.items()},
            "env_replay_aug_fraction": round((parts["env_step"] + sample + aug) / total, 3),
            "timings": {k: t.record() for k, t in timings.items()}}


def replay_memory(transitions: int, frame_shape: tuple[int, ...], action_shape, action_dtype) -> dict:
    """Frame-array size and peak resident memory of a fresh process that fills a replay buffer
    (a subprocess, so that what this process already holds does not hide the peak)."""
    # dr2_lite.bench is imported as in a bench process, so that the baseline r0 holds the same modules
    code = (f"import resource, numpy as np, dr2_lite.bench; from dr2_lite.bench_inputs import filled_replay; "
            f"r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss; "
            f"b = filled_replay({transitions}, {tuple(frame_shape)!r}, action_shape={tuple(action_shape)!r}, "
            f"action_dtype=np.{np.dtype(action_dtype).name}); "
            f"print(b.frames.nbytes, r0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    frames, before, after = (int(x) for x in out[-3:])
    return {"transitions": transitions, "frames_bytes": frames, "frames_MB": round(frames / 2 ** 20, 1),
            "peak_rss_MB": round(after / 1024, 1), "peak_rss_increase_MB": round((after - before) / 1024, 1)}


def bench(quick: bool = False, threads: int | None = None, log=print, device: str = "auto") -> dict:
    """Run every measurement; returns the report dict (see the module docstring).

    Every DR2 setting is timed at the CPU preset's batch (128); at the paper's batch (512) only base
    and DR2, to keep the full run near 10 minutes. ``quick``: batch 32, sac only, under a minute.
    ``device`` (``auto``, ``cpu``, ``cuda``): where the updates (and their reference) run; the env,
    replay and memory figures are the host's.
    """
    dev = resolve_device(device)
    tune_allocator()
    if threads:
        torch.set_num_threads(threads)
    n_upd = 3 if quick else 5
    batches = [32] if quick else [128, 512]
    agents = ["sac"] if quick else [a for a, s in AGENTS.items() if s.kind == "continuous"]
    report = {"machine": cpu_name(), "python": sys.version.split()[0],
              "torch": torch.__version__, "torch_threads": torch.get_num_threads(), "quick": quick,
              "device": describe(dev)}

    # Memory first, while the process is small.
    report["memory"] = {
        "dmc_100k_env_steps": replay_memory(2000 if quick else 50_000, (3, 84, 84), (1,), np.float32),
        "atari_100k_agent_steps": replay_memory(2000 if quick else 100_000, (1, 84, 84), (), np.int64)}
    if quick:
        report["memory"]["note"] = "quick: 2000 transitions only"
    for k, v in report["memory"].items():
        if isinstance(v, dict):
            log(f"replay {k:<24} {v['transitions']:>7} transitions: frames {v['frames_MB']} MB, "
                f"process peak RSS {v['peak_rss_MB']} MB (+{v['peak_rss_increase_MB']} MB for the buffer)")

    peak_n = 1024 if quick else 2048
    peak, peak_timing = matmul_peak(peak_n, device=dev)
    report["matmul_peak_gflops"] = round(peak, 1)
    report["matmul_peak_timing"] = {"n": peak_n, **peak_timing.record()}
    log(f"dense fp32 matmul on {report['device']}: {peak:.1f} GFLOP/s")

    replays = bench_replays()
    report["updates"] = {}
    for batch in batches:
        settings = ["base", "dr2"] if quick or batch > 128 else list(DR2_SETTINGS)
        ref_a, ref_flop = reference_speed(batch, n_upd, dev)
        rows, timings = {}, {}
        for agent in agents:
            for setting in settings:
                variant, dr2_args = DR2_SETTINGS[setting]
                timings[agent, setting], flop = agent_speed(agent, variant, batch, replays, n_upd, dev, dr2_args)
                rows[f"{agent} {setting}"] = update_row(timings[agent, setting], flop,
                                                        None if setting == "base" else timings[agent, "base"])
        if batch <= 128:  # bf16 autocast of the convs: only worth it on CPUs with AMX / AVX512-BF16
            for setting in ("base", "dr2"):  # bf16_speedup: against the same setting in fp32
                variant, dr2_args = DR2_SETTINGS[setting]
                timing, flop = agent_speed("sac", variant, batch, replays, n_upd, dev, dr2_args, bf16_convs=True)
                timings["sac", f"{setting} bf16_convs"] = timing
                rows[f"sac {setting} bf16_convs"] = {
                    **update_row(timing, flop, None if setting == "base" else timings["sac", "base bf16_convs"]),
                    "bf16_speedup": round(timing.per_s / timings["sac", setting].per_s, 3)}
        ref_b, _ = reference_speed(batch, n_upd, dev)  # again at the end: the mean of both brackets the agents
        ref = (ref_a.per_s + ref_b.per_s) / 2
        for (agent, setting), timing in timings.items():
            rows[f"{agent} {setting}"]["update_ratio"] = round(timing.per_s / ref, 3)
        report["updates"][str(batch)] = {
            "reference": {"updates_per_s": round(ref, 3), "gflop_per_update": round(ref_flop / 1e9, 2),
                          "achieved_gflops": round(ref * ref_flop / 1e9, 1),
                          "fraction_of_matmul_peak": round(ref * ref_flop / 1e9 / peak, 3),
                          "timings": [ref_a.record(), ref_b.record()], "flop_per_update": ref_flop},
            **rows}
        log(f"\nbatch {batch} on {report['device']}: reference {ref:.2f} upd/s ({ref * ref_flop / 1e9:.1f} GFLOP/s)")
        for name, row in rows.items():
            cost = f"DR2 cost {row['dr2_cost_ratio']:.2f}x base" if "dr2_cost_ratio" in row else ""
            log(f"  {name:<34} {row['updates_per_s']:6.2f} upd/s  {row['update_ratio']:5.2f}x reference  "
                f"{row['achieved_gflops']:6.1f} GFLOP/s  {cost}")

    if not quick:
        report["atari_updates"] = atari_updates(replays, n_upd, log)
        report["torch_compile"] = compile_speed(128, n_upd)
        log(f"\ntorch.compile (sac base, batch 128): {report['torch_compile']}")
        report["allocator"] = allocator_effect(128, torch.get_num_threads())
        log(f"glibc malloc thresholds (reference, batch 128, fresh processes): {report['allocator']}")

    report["env_steps_per_s"], report["env_timings"] = {}, {}
    tasks = ["cartpole_swingup"] if quick else [t for t in TASKS if t != "walker_stand"]
    for task in tasks:
        timing, repeat = env_speed(task, 30 if quick else 250)
        report["env_steps_per_s"][task] = round(timing.per_s * repeat, 1)
        report["env_timings"][task] = {"agent_steps": timing.calls, "seconds": timing.seconds, "action_repeat": repeat}
        log(f"env {task:<20} {report['env_steps_per_s'][task]:8.1f} env steps/s (render included)")
    report.update(_atari_speed(quick, log))

    batch = 32 if quick else 128
    report["iteration_breakdown"] = {"task": "cartpole_swingup", "agent": "sac", "batch": batch,
                                     **iteration_breakdown("cartpole_swingup", "sac", batch, replays, n_upd)}
    log(f"\ntraining iteration (cartpole_swingup, sac, batch {batch}): "
        + ", ".join(f"{k} {v:.0%}" for k, v in report["iteration_breakdown"]["fraction"].items()))
    return report


def atari_updates(replays: dict, n: int, log) -> dict:
    """Updates/s of every Atari agent, base and DR2, at its own batch, relative to the DMC reference
    update at batch 32 measured around them. One "update" here is one agent step's learning, i.e.
    ``updates_per_step`` gradient steps (2 for ``playvirtual_atari``, as in SPR/PlayVirtual)."""
    ref_a, _ = reference_speed(32, n)
    rows, timings = {}, {}
    for agent in [a for a, spec in AGENTS.items() if spec.kind == "discrete"]:
        cfg = AGENTS[agent].config()
        for setting in ("base", "dr2", "dr2 meta_every=4"):  # base first: the others are relative to it
            variant, dr2_args = DR2_SETTINGS[setting]
            timings[agent, setting], flop = agent_speed(agent, variant, cfg.batch_size, replays, n, dr2_args=dr2_args)
            rows[f"{agent} {setting}"] = {"batch": cfg.batch_size, "updates_per_step": cfg.updates_per_step,
                                          **update_row(timings[agent, setting], flop,
                                                       None if setting == "base" else timings[agent, "base"])}
    ref_b, _ = reference_speed(32, n)
    ref = (ref_a.per_s + ref_b.per_s) / 2
    log(f"\nAtari agents (reference at batch 32: {ref:.2f} upd/s)")
    for (agent, setting), timing in timings.items():
        row = rows[f"{agent} {setting}"]
        row["update_ratio"] = round(timing.per_s / ref, 3)
        cost = f"DR2 cost {row['dr2_cost_ratio']:.2f}x base" if "dr2_cost_ratio" in row else ""
        log(f"  {agent + ' ' + setting:<40} batch {row['batch']:>3} {row['updates_per_s']:6.2f} upd/s  {cost}")
    return {"reference_batch32_updates_per_s": round(ref, 3),
            "reference_batch32_timings": [ref_a.record(), ref_b.record()], **rows}


def _atari_speed(quick: bool, log) -> dict:
    """Atari agent steps/s per game (env alone), with the timings they come from."""
    out, timings = {}, {}
    for game in (["Pong"] if quick else ["Pong", "MsPacman", "Breakout"]):
        env = make_env(game, seed=0)
        timing = agent_steps_timing(env, 200 if quick else 2000)
        env.close()
        out[game], timings[game] = round(timing.per_s, 1), timing.record()
        log(f"atari {game:<18} {out[game]:8.1f} agent steps/s")
    return {"atari_agent_steps_per_s": out, "atari_timings": timings}


def script_main(doc: str, run, add_arguments=lambda parser: None, argv=None) -> int:
    """``main`` of a ``benchmarks/`` script: its own options (``add_arguments(parser)``), then ``--threads``
    and ``--json``; ``run(args)`` returns the report, also written to ``--json`` when one is given."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    add_arguments(parser)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1, as a sweep job runs)")
    parser.add_argument("--json", help="also write the report here (default: no file)")
    args = parser.parse_args(argv)
    report = run(args)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def main(args) -> int:
    """``python -m dr2_lite bench [--quick] [--json FILE]`` (parser in ``cli.py``)."""
    report = bench(quick=args.quick, threads=args.threads, device=args.device)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return 0
