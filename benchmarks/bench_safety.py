"""Safety-layer speed on the standard scene (180 candidates, 3 s at 0.1 s, 50 agents x 6 modes on a
four-lane highway, benchmarks/safety_scene.py), each against a reference measured in the same run:

- screening: the layer's continuous screening vs a plain loop of `fcl.collide` over every
  (candidate, time, agent mode) at the samples and 0.02 s between them; verdicts must agree (a
  difference is counted and reported);
- the whole pipeline per tick: median and p99 over seeded scenes;
- OSQP: a solve on the set-up solver (its iterates reset) vs setup plus solve of the same problem;
- casadi MPC: a solve on the built function;
- memory: resident set size over many cycles (it must stay flat).
"""
from __future__ import annotations

import os
import platform
import resource
import time

import fcl
import numpy as np

from cogad.benchmarks.safety_scene import highway_scene
from cogad.safety.config import SafetyConfig
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE
from cogad.safety.densify import densify, within_speed_limits
from cogad.safety.mpc import BicycleMpc
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.screening import agent_tracks, screen
from cogad.safety.smoothing import SmoothingLimits, TrajectorySmoother, solve_with_qpsolvers


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def _transform(x: float, y: float, yaw: float) -> fcl.Transform:
    return fcl.Transform(np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]), np.array([x, y, 0.0]))


PIPELINE_SEEDS = range(20)  # the pipeline's scenes: the standard scene at 20 seeds of its traffic
NAIVE_SUBSTEPS = 5  # the plain loop looks every 0.02 s between the 0.1 s samples


def _naive_screen(dense, tracks, length, width) -> np.ndarray:
    """The reference: every (candidate, time, agent mode) pair through fcl.collide, at the samples and
    NAIVE_SUBSTEPS - 1 points between each two (both boxes moving linearly), objects reused."""
    ego = fcl.CollisionObject(fcl.Box(length, width, 1.0), fcl.Transform())
    agents = [fcl.CollisionObject(fcl.Box(float(l), float(w), 1.0), fcl.Transform()) for l, w in zip(tracks.length, tracks.width)]
    request = fcl.CollisionRequest()
    hit = np.zeros(dense.count, bool)
    fractions = np.arange(1, NAIVE_SUBSTEPS + 1) / NAIVE_SUBSTEPS
    for n in range(dense.count):
        for s in range(dense.xy.shape[1] - 1):
            for f in fractions:
                e_xy = dense.xy[n, s] + f * (dense.xy[n, s + 1] - dense.xy[n, s])
                ego.setTransform(_transform(*e_xy, dense.yaw[n, s] + f * (dense.yaw[n, s + 1] - dense.yaw[n, s])))
                for m, agent in enumerate(agents):
                    a_xy = tracks.xy[m, s] + f * (tracks.xy[m, s + 1] - tracks.xy[m, s])
                    agent.setTransform(_transform(*a_xy, tracks.yaw[m, s] + f * (tracks.yaw[m, s + 1] - tracks.yaw[m, s])))
                    if fcl.collide(ego, agent, request, fcl.CollisionResult()) > 0:
                        hit[n] = True
                        break
                if hit[n]:
                    break
            if hit[n]:
                break
    return hit


def _stats(values) -> dict:
    a = np.asarray(values) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "n": len(a)}


def run(repeats: int = 200, memory_cycles: int = 10_000, naive: bool = True, markdown: str | None = None) -> dict:
    vehicle, config = HIGHWAY_ENV_VEHICLE, SafetyConfig()  # the stack's car (cogad.stack.planner.STACK_VEHICLE)
    length, width = vehicle.length + 2 * config.longitudinal_margin_m, vehicle.width + 2 * config.lateral_margin_m
    candidates, agents, ego = highway_scene(0)
    dense = densify(candidates.waypoints, candidates.dt, ego.speed, config.dt, config.horizon_s)
    tracks = agent_tracks(agents, dense.t, config.min_confidence, config.min_mode_prob)
    screen(dense, tracks, length, width)  # warm-up
    screen_times, result = [], None
    for _ in range(repeats):
        result = screen(dense, tracks, length, width, config.near_distance_m)
        screen_times.append(result.timing_s)
    figures = {"screening": _stats(screen_times), "screen_fcl_calls": result.fcl_calls,
               "colliding_candidates": int(result.collides.sum()), "candidates": dense.count, "tracks": tracks.count}
    if naive:
        start = time.perf_counter()
        reference = _naive_screen(dense, tracks, length, width)
        naive_s = time.perf_counter() - start
        figures["naive_screening_ms"] = naive_s * 1e3
        figures["naive_speedup"] = naive_s * 1e3 / figures["screening"]["median_ms"]
        figures["verdicts_identical"] = bool(np.array_equal(reference, result.collides))
        figures["verdicts_differing"] = int((reference != result.collides).sum())
        figures["naive_fcl_calls"] = dense.count * (dense.xy.shape[1] - 1) * NAIVE_SUBSTEPS * tracks.count

    # whole pipeline over different seeded scenes (a fresh scene each tick, as traffic moves)
    layer = SafetyLayer(vehicle, config)
    scenes = [highway_scene(seed) for seed in PIPELINE_SEEDS]
    warm_c, warm_a, warm_e = scenes[0]
    layer.plan(warm_c, warm_e, warm_a)
    ticks, statuses = [], {}
    stage_times: dict[str, list[float]] = {}
    for k in range(repeats):
        c, a, e = scenes[k % len(scenes)]
        start = time.perf_counter()
        traj = layer.plan(c, e, a)
        ticks.append(time.perf_counter() - start)
        statuses[traj.status.value] = statuses.get(traj.status.value, 0) + 1
        for name, value in traj.timings_s.items():
            stage_times.setdefault(name, []).append(value)
    figures["pipeline"] = _stats(ticks)
    figures["pipeline_statuses"] = statuses
    # the standalone screening of the same scenes, so that the pipeline's screen stage is compared
    # with the screening it does, scene for scene
    alone = []
    for k in range(repeats):
        c, a, e = scenes[k % len(scenes)]
        d = within_speed_limits(densify(c.waypoints, c.dt, e.speed, config.dt, config.horizon_s), e.accel,
                                vehicle.max_accel, vehicle.max_brake, vehicle.max_jerk)  # as the pipeline does
        alone.append(screen(d, agent_tracks(a, d.t, config.min_confidence, config.min_mode_prob), length, width,
                            config.near_distance_m).timing_s)
    figures["screening_pipeline_scenes"] = _stats(alone)
    figures["pipeline_stages_median_ms"] = {k: float(np.median(v) * 1e3) for k, v in stage_times.items()}

    # OSQP: warm update + solve against a cold setup + solve of the same problem
    smoother = TrajectorySmoother(config.steps, config.dt, SmoothingLimits(vehicle.max_accel, vehicle.max_brake,
                                  vehicle.max_jerk, vehicle.max_lateral_accel, vehicle.max_curvature))
    one = dense.take(np.array([int(np.argmax(~result.collides))]))
    problem = smoother.build(one.xy[0, 1:], np.full(config.steps, 0.5), ego.speed, 0.0, 0.0, one.speed[0, 1:], one.yaw[0, 1:])
    smoother.solve_osqp(problem)
    warm = [smoother.solve_osqp(problem).time_s for _ in range(repeats)]
    cold = []
    for _ in range(min(repeats, 50)):
        fresh = TrajectorySmoother(config.steps, config.dt, smoother.limits)
        cold.append(fresh.solve_osqp(problem).time_s)
    figures["osqp_warm"] = _stats(warm)
    figures["osqp_cold_setup_and_solve"] = _stats(cold)
    # the active-set solver on the same problem (the smoother's first choice)
    figures["active_set_solver_" + str(smoother.active_set_solver)] = _stats(
        [solve_with_qpsolvers(problem, config.steps, smoother.active_set_solver).time_s for _ in range(min(repeats, 50))])

    mpc = BicycleMpc(int(round(config.handoff_horizon_s / config.dt)), config.dt, vehicle)
    ref_xy = np.stack([np.arange(1, 51) * 0.1 * ego.speed, np.zeros(50)], -1)
    mpc.solve(ego.speed, 0.0, 0.0, ref_xy, np.full(50, ego.speed))
    figures["mpc_warm"] = _stats([mpc.solve(ego.speed, 0.0, 0.0, ref_xy, np.full(50, ego.speed)).time_s
                                  for _ in range(repeats)])

    # memory: resident set over many pipeline cycles
    rss = [_rss_mb()]
    for k in range(memory_cycles):
        c, a, e = scenes[k % len(scenes)]
        layer.plan(c, e, a)
        if (k + 1) % max(memory_cycles // 10, 1) == 0:
            rss.append(_rss_mb())
    figures["memory_rss_mb"] = rss
    figures["memory_growth_mb_second_half"] = rss[-1] - rss[len(rss) // 2]
    figures["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    text = format_report(figures, memory_cycles)
    print(text)
    if markdown:
        with open(markdown, "w") as fh:
            fh.write(text + "\n")
    return figures


def format_report(f: dict, cycles: int) -> str:
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    daqp = next(k for k in f if k.startswith("active_set_solver_"))
    lines = [f"machine: {machine}", "",
             "| measurement | median | p99 | target | reference in the same run |", "|---|---|---|---|---|",
             f"| screening, {f['candidates']} candidates x {f['tracks']} agent modes x 30 steps | "
             f"{f['screening']['median_ms']:.2f} ms | {f['screening']['p99_ms']:.2f} ms | < 10 ms | "
             + (f"plain fcl.collide loop {f['naive_screening_ms']:.0f} ms ({f['naive_fcl_calls']} calls): "
                f"{f['naive_speedup']:.0f}x faster, verdicts identical: {f['verdicts_identical']} "
                f"({f['verdicts_differing']} differ) |" if "naive_speedup" in f else "not run |"),
             f"| screening of the pipeline's {len(PIPELINE_SEEDS)} scenes | {f['screening_pipeline_scenes']['median_ms']:.2f} ms | "
             f"{f['screening_pipeline_scenes']['p99_ms']:.2f} ms | | the pipeline's screen stage: "
             f"{f['pipeline_stages_median_ms'].get('screen', float('nan')):.2f} ms (target: at most 3 ms more) |",
             f"| whole pipeline per tick | {f['pipeline']['median_ms']:.2f} ms | {f['pipeline']['p99_ms']:.2f} ms | "
             f"median < 25 ms, p99 < 50 ms | statuses {f['pipeline_statuses']} |",
             f"| OSQP solve, set up once | {f['osqp_warm']['median_ms']:.3f} ms | {f['osqp_warm']['p99_ms']:.3f} ms | < 1 ms | "
             f"cold setup + solve {f['osqp_cold_setup_and_solve']['median_ms']:.3f} ms |",
             f"| DAQP solve through qpsolvers (the smoother's first choice) | {f[daqp]['median_ms']:.3f} ms | "
             f"{f[daqp]['p99_ms']:.3f} ms | | the same problem as OSQP's |",
             f"| casadi bicycle MPC (5 s at 0.1 s) solve | {f['mpc_warm']['median_ms']:.2f} ms | {f['mpc_warm']['p99_ms']:.2f} ms | < 10 ms | |",
             "", "pipeline stages (median ms): " + ", ".join(f"{k} {v:.2f}" for k, v in f["pipeline_stages_median_ms"].items()),
             f"FCL calls in screening: {f['screen_fcl_calls']}; colliding candidates: {f['colliding_candidates']} of {f['candidates']}",
             f"memory over {cycles} cycles (RSS MB at each tenth): " + ", ".join(f"{v:.0f}" for v in f["memory_rss_mb"])
             + f"; growth over the second half {f['memory_growth_mb_second_half']:.1f} MB"]
    return "\n".join(lines)
