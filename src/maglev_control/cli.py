"""The ``maglev`` command line.

``maglev --help`` lists the commands; ``maglev COMMAND --help`` their options.
Quantities take units: ``--delay 1ms``, ``--initial-gap 16mm``, ``--dt 10us``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

from .canbus.delaymodel import DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION
from .engine.result import json_safe as _json_safe
from .errors import MaglevError

_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
_GAP_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}
_FREQ_UNITS = {"hz": 1.0, "khz": 1e3, "mhz": 1e6}


def parse_quantity(text: str, units: dict[str, float], default_unit: str) -> float:
    """Parse ``"1.5ms"``, ``"2e-3"`` (in ``default_unit``) or ``"250 us"`` into SI."""
    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Zµ]*)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"cannot read {text!r} as a number with a unit")
    value, unit = float(m.group(1)), (m.group(2) or default_unit)
    key = unit if unit in units else unit.lower()
    if key not in units:
        raise argparse.ArgumentTypeError(
            f"unknown unit {unit!r} in {text!r}; use one of {', '.join(units)}")
    return value * units[key]


def _time(text: str) -> float:
    return parse_quantity(text, _TIME_UNITS, "s")


def _time_range(text: str) -> tuple[float, float]:
    """``2ms`` (constant) or ``1ms..3ms`` (uniform range)."""
    lo, sep, hi = text.partition("..")
    a, b = _time(lo), (_time(hi) if sep else 0.0)
    if sep and b < a:
        raise argparse.ArgumentTypeError(f"{text}: a range is written low..high "
                                         f"({hi}..{lo})")
    return (a, b)


def _gap(text: str) -> float:
    return parse_quantity(text, _GAP_UNITS, "m")


#: the shipped guideway cases (guideway.CASES; kept here so that building the parser
#: imports no compiled code)
GUIDEWAY_CASES = ("li2015-two-point", "seed-one-point", "four-point-bogie")


def _freq(text: str) -> float:
    return parse_quantity(text, _FREQ_UNITS, "hz")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"must be > 0 and finite (allowed range (0, inf)), "
                                         f"got {text!r}")
    return v


def _param(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"controller parameter must be NAME=VALUE, got {text!r}")
    k, v = text.split("=", 1)
    low = v.strip().lower()
    if low in ("true", "false"):
        return k.strip(), low == "true"
    try:
        return k.strip(), float(v)
    except ValueError:
        return k.strip(), v.strip()


def _delay_arg(text: str):
    """``can``, or a measurement delay: with a unit (``1ms``, ``250us``), or a bare number
    of seconds no larger than 0.1 (a bare ``1`` meant 1 s: the run hit the rail and exited
    0, where the user surely meant 1 ms)."""
    if text.strip().lower() == "can":
        return "can"
    v = _time(text)
    if re.fullmatch(r"\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*", text) and v > 0.1:
        raise argparse.ArgumentTypeError(
            f"a bare {text.strip()!r} is read as {v:g} s, far beyond a levitation loop's "
            f"delay; write the unit: {text.strip()}ms or {text.strip()}s")
    if v < 0.0:
        raise argparse.ArgumentTypeError(f"a delay cannot be negative, got {text!r}")
    return v


def _cmd_canbus(args: argparse.Namespace) -> int:
    import numpy as np

    from .canbus import CanBus, background_messages, loop_messages, parse_bitrate, response_times
    from .canbus.bus import delay_summary
    from .errors import ConfigurationError
    from .plotting import plot_can_delays

    if not 1 <= args.traffic_seeds <= 100:
        raise ConfigurationError(f"--traffic-seeds must be in [1, 100], got "
                                 f"{args.traffic_seeds}")
    rate = parse_bitrate(args.bitrate)
    loop = loop_messages(args.period, args.priority, command=args.command_frame,
                         buffer=args.buffer)
    sensor = loop[0].name
    seeds = list(range(args.traffic_seed, args.traffic_seed + args.traffic_seeds))
    print(f"maglev canbus: {rate} bit/s, target load {args.load:g}, sensor frame id "
          f"0x{loop[0].can_id:03X} every {args.period * 1e3:g} ms, {args.seconds:g} s of "
          f"traffic on each of {len(seeds)} background draws (traffic seeds "
          f"{seeds[0]}..{seeds[-1]}; node clocks within +-{args.drift_ppm:g} ppm, release "
          f"jitter {args.jitter:g} of the period) ...", file=sys.stderr)
    runs = []  # (traffic seed, messages, result, analytic bound, unschedulable names)
    for ts in seeds:
        bg = background_messages(rate, args.load, reserved=loop, seed=ts,
                                 jitter_fraction=args.jitter, drift_ppm=args.drift_ppm)
        bus = CanBus(loop + bg, rate, bit_error_rate=args.ber, hop_latency_s=args.hop_latency,
                     seed=args.seed)
        res = bus.run(args.seconds)
        rt = response_times(bus.messages, rate)
        runs.append((ts, bus.messages, res, rt[sensor].R_s + res.hop_latency_s,
                     [r.name for r in rt.values() if not r.schedulable]))
    per_seed = []
    for ts, msgs, res, bound, unsched in runs:
        st = res.delay_statistics(sensor)
        per_seed.append({"traffic_seed": ts, "background_messages": len(msgs) - len(loop),
                         "offered_load": res.offered_load, "carried_load": res.load,
                         "frames_sent": res.frames_sent, "error_frames": res.error_frames,
                         "delay_s": {k: st[k] for k in ("mean", "p50", "p99", "max")},
                         "samples": st["samples"], "lost": st["lost"],
                         "analytic_bound_s": bound, "unschedulable": unsched,
                         "wall_s": res.wall_s})
    delays = [res.delays(sensor) for _, _, res, _, _ in runs]
    lost = [res.logs[sensor].lost for _, _, res, _, _ in runs]
    pooled_d = np.concatenate([d[~lo] for d, lo in zip(delays, lost, strict=True)])
    bound = max(r[3] for r in runs)
    frames = sum(r[2].frames_sent for r in runs)
    wall = sum(r[2].wall_s for r in runs)
    print(f"achieved load: offered {min(p['offered_load'] for p in per_seed):.4f}.."
          f"{max(p['offered_load'] for p in per_seed):.4f}, carried "
          f"{min(p['carried_load'] for p in per_seed):.4f}.."
          f"{max(p['carried_load'] for p in per_seed):.4f} (target {args.load:g}); "
          f"{frames} frames, {frames / max(wall, 1e-9):.0f} per second of wall time")
    if len(seeds) > 1:
        print(f"{sensor} delay [ms] per traffic seed:")
        for p in per_seed:
            d = p["delay_s"]
            if d["max"] is not None:
                print(f"  seed {p['traffic_seed']:3d}: mean {d['mean'] * 1e3:.4f}  p99 "
                      f"{d['p99'] * 1e3:.4f}  max {d['max'] * 1e3:.4f}")
    pooled = delay_summary(pooled_d) if pooled_d.size else None
    if pooled is not None:
        means = [p["delay_s"]["mean"] for p in per_seed if p["delay_s"]["mean"] is not None]
        p99s = [p["delay_s"]["p99"] for p in per_seed if p["delay_s"]["p99"] is not None]
        print(f"{sensor} delay [ms], {'pooled over the seeds' if len(seeds) > 1 else 'all'}: "
              f"mean {pooled['mean'] * 1e3:.4f}  p50 {pooled['p50'] * 1e3:.4f}  p99 "
              f"{pooled['p99'] * 1e3:.4f}  max {pooled['max'] * 1e3:.4f}"
              + (f"; spread across seeds: mean {min(means) * 1e3:.4f}..{max(means) * 1e3:.4f}, "
                 f"p99 {min(p99s) * 1e3:.4f}..{max(p99s) * 1e3:.4f}" if len(seeds) > 1 else ""))
    print(f"analytic worst case (Davis et al. 2007, incl. {args.hop_latency * 1e3:g} ms of "
          f"hops; the largest over the seeds): {bound * 1e3:.4f} ms"
          + ("" if np.isfinite(bound) else " (unschedulable: the busy period does not end "
             "within the period)"))
    n_samples = sum(p["samples"] for p in per_seed)
    n_lost = sum(p["lost"] for p in per_seed)
    print(f"samples lost or overwritten: {n_lost} of {n_samples}")
    unsched = sorted({n for p in per_seed for n in p["unschedulable"]})
    if unsched:
        print(f"unschedulable by the analysis (the worst-case response time bound exceeds "
              f"the message's period or deadline; the simulated bus may still deliver "
              f"them, as above): {', '.join(unsched[:8])}"
              + (" ..." if len(unsched) > 8 else ""))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv = out / "delays.csv"
    rows = np.concatenate([np.column_stack([np.full(d.size, ts), r.logs[sensor].activation, d,
                                            lo.astype(int)])
                           for (ts, _, r, _, _), d, lo in zip(runs, delays, lost, strict=True)])
    np.savetxt(csv, rows, delimiter=",", header="traffic_seed,sample_time_s,delay_s,lost",
               comments="", fmt=("%d", "%.9g", "%.9g", "%d"))
    png = out / "delays.png"
    plot_can_delays(pooled_d, bound, png,
                    f"{sensor} over {rate // 1000} kbit/s, load {args.load:g}, "
                    f"{len(seeds)} traffic seed{'s' if len(seeds) > 1 else ''}")
    summary = {"bitrate": rate, "target_load": args.load, "traffic_seeds": seeds,
               "drift_ppm": args.drift_ppm, "jitter_fraction": args.jitter,
               "delay_s": pooled, "analytic_bound_s": bound, "samples": n_samples,
               "lost": n_lost, "unschedulable": unsched, "per_seed": per_seed, "wall_s": wall}
    (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2))
    print(f"wrote {csv}\n      {png}\n      {out / 'summary.json'}")
    return 0


def _cmd_export_c(args: argparse.Namespace) -> int:
    from .export import export_c

    controller = args.controller if (args.controller or args.scenario) else "pd"
    res = export_c(controller, out=args.out, params=dict(args.param or []) or None,
                   scenario=args.scenario, float_type=args.float_type, name=args.name,
                   period_s=None if args.rate is None else 1.0 / args.rate)
    d = res.describe()
    src = res.sources
    print(f"maglev export-c: {d['name']} ({d['float']}), {len(d['parameters'])} parameters, "
          f"{len(d['state'])} states, signals {', '.join(d['signals']) or 'none'}")
    for note in d["notes"]:
        print(f"  note: {note}")
    print(f"  {src.name}_step(&st, &prm, t_s, gap_m, {src.layout.channel_2}, current_A, "
          f"reference_m, &sig) -> current command [A]")
    print(f"wrote {res.header}\n      {res.source}")
    return 0


def _simulate_scenario(args: argparse.Namespace) -> int:
    from .engine import simulate_batch
    from .scenario import load_scenario

    sc = load_scenario(args.scenario)
    ctrl = sc.controller(args.controller, **dict(args.param or []))
    grid = sc.grid(**({"duration_s": args.duration} if args.duration is not None else {}))
    print(f"maglev: scenario {sc.name!r} ({sc.path}) with controller {ctrl.name!r}, "
          f"{grid.duration_s:g} s", file=sys.stderr)
    t0 = time.perf_counter()
    res = simulate_batch([sc.run_spec(ctrl)], grid, engine=args.engine,
                         controller_impl=args.controller_impl)[0]
    res.meta["scenario"] = sc.describe()
    return _write_run(res, args, time.perf_counter() - t0)


def _write_run(res, args: argparse.Namespace, wall: float) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fmt = getattr(args, "format", "csv")
    csv = res.to_parquet(out / "trajectory.parquet") if fmt == "parquet" else \
        res.to_csv(out / "trajectory.csv")
    png = out / "trajectory.png"
    res.plot(png)
    sig_png = _plot_signals(res, out / "signals.png")
    summary = res.summary()
    summary.update({"wall_time_s": wall, "settings": res.meta})
    js = out / "summary.json"
    js.write_text(json.dumps(_json_safe(summary), indent=2, default=str))
    print(f"status: {res.status} — {res.message}")
    st, sf = summary["settling_time_s"], summary.get("settling_time_final_value_s", math.inf)

    def _s(x):
        return f"{x:.4g} s" if math.isfinite(x) else "not settled"

    print(f"settling time (2 % band): {_s(st)} about the target, {_s(sf)} about the final "
          f"value")
    print(f"overshoot: {summary['overshoot_percent']:.3g} %   "
          f"steady-state error: {summary['steady_state_error_m'] * 1e3:.4g} mm   "
          f"peak current: {summary['peak_current_A']:.4g} A")
    print(f"wrote {csv}\n      {png}\n      {js}" + (f"\n      {sig_png}" if sig_png else ""))
    return 0


def _plot_signals(res, path: Path):
    """The controller's signals (an adaptive law's estimate converging), with the plant's
    mass (nominal + offset, then the mass step) beside a mass estimate."""
    from .plotting import plot_signals

    if not res.signals:
        return None
    plant = res.meta.get("plant", {})
    true = None
    if "m_hat_kg" in res.signals and isinstance(plant, dict):
        m0 = plant.get("mass_kg", 100.0) + plant.get("mass_offset_kg", 0.0)
        dist = plant.get("disturbance") or {}
        dm, ts = dist.get("mass_step_kg", 0.0), dist.get("mass_step_time_s", 0.0)
        t_end = float(res.time[-1])
        true = ([0.0, ts, t_end], [m0, m0 + dm, m0 + dm]) if dm else ([0.0, t_end], [m0, m0])
    return plot_signals(res, path, true_mass_kg=true)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .controllers import get_controller
    from .engine import simulate
    from .plants import PlantModel
    from .sensors import SensorModel

    if args.scenario:
        return _simulate_scenario(args)

    plant = PlantModel(input=args.plant_input, current_limit_A=args.current_limit)
    ctrl = get_controller(args.controller or "pd", **dict(args.param or []))
    duration = 5.0 if args.duration is None else args.duration
    start: Any = args.start if args.initial_gap is None else args.initial_gap
    sensor = SensorModel(gap_noise_m=args.gap_noise, velocity_noise_m_s=args.velocity_noise,
                         current_noise_A=args.current_noise)
    from .errors import ConfigurationError

    can_opts = {"--bus-load": ("bus_load", 0.6), "--bitrate": ("bitrate", "500k"),
                "--priority": ("priority", "lowest"), "--sensor-period": ("sensor_period", 1e-3)}
    given = [flag for flag, (name, _) in can_opts.items() if getattr(args, name) is not None]
    if args.delay != "can" and given:
        verb = "applies" if len(given) == 1 else "apply"
        raise ConfigurationError(f"{', '.join(given)} only {verb} with --delay can (the CAN-bus "
                                 f"delay model); this run has a constant delay")
    for name, default in can_opts.values():
        if getattr(args, name) is None:
            setattr(args, name, default)
    if args.delay == "can":
        from .canbus import CanBusDelay

        delay = CanBusDelay(load=args.bus_load, bitrate=args.bitrate, priority=args.priority,
                            period_s=args.sensor_period)
        delay_text = (f"CAN bus {args.bitrate} at load {args.bus_load:g}, sensor every "
                      f"{args.sensor_period * 1e3:g} ms")
    else:
        delay = args.delay
        delay_text = f"{args.delay * 1e3:g} ms"
    print(f"maglev: simulating {duration:g} s with controller {ctrl.name!r}, delay "
          f"{delay_text}, dt {args.dt:g} s, {args.rate:g} Hz "
          f"(the first run in a fresh environment compiles the kernel, about a minute)",
          file=sys.stderr)
    t0 = time.perf_counter()
    res = simulate(ctrl, plant, duration_s=duration, dt_s=args.dt,
                   controller_rate_Hz=args.rate, target_gap_m=args.target_gap, start=start,
                   delay=delay, actuation_delay_s=args.actuation_delay, sensor=sensor,
                   seed=args.seed, record_every=args.record_every, engine=args.engine,
                   controller_impl=args.controller_impl)
    return _write_run(res, args, time.perf_counter() - t0)


def _cmd_plant(args: argparse.Namespace) -> int:
    import numpy as np

    from .plants import ElectromagnetParams

    p = ElectromagnetParams()
    x0 = args.gap if args.gap is not None else p.target_gap_m
    A, _ = p.linearise(x0)
    print("Table 1 electromagnet (derived quantities)")
    print(f"  pole area A            {p.pole_area_m2:.6g} m^2")
    print(f"  force constant k_F     {p.force_constant:.6g} N m^2/A^2  (F = k_F (i/x)^2, Eq. 4)")
    print(f"  kappa = k_F/m          {p.kappa:.6g} m^3/(A^2 s^2)")
    print(f"  L(x) at {x0 * 1e3:g} mm        {p.inductance(x0) * 1e3:.2f} mH (Eq. 6; used by the "
          f"models)  vs printed {p.printed_inductance_H * 1e3:.1f} mH")
    print(f"  equilibrium current    {p.equilibrium_current(x0):.4f} A")
    poles = ", ".join(f"{z.real:+.3f}" for z in np.linalg.eigvals(A))
    print(f"  open-loop poles        {poles} 1/s")
    return 0


def _fmt(a) -> str:
    import numpy as np

    a = np.atleast_1d(np.asarray(a))
    if np.iscomplexobj(a):
        return "[" + ", ".join(f"{z.real:+.4g}{z.imag:+.4g}j" if abs(z.imag) > 1e-12
                               else f"{z.real:+.4g}" for z in a) + "]"
    return np.array2string(a, precision=6, suppress_small=False, max_line_width=100)


def _cmd_design(args: argparse.Namespace) -> int:
    import numpy as np

    from .design import design_arc
    from .errors import RiccatiError
    from .plants import StateDelayTerm

    if args.a2 is not None:
        a2 = np.diag(args.a2)
        a2_note = "given"
    elif args.a2_seed is not None:
        a2 = StateDelayTerm.paper_draw(args.a2_seed, tau_s=1e-3).matrix
        a2_note = f"paper draw diag(0.03 randi(10), 0.001 randi(20)), seed {args.a2_seed}"
    else:
        a2 = None
        a2_note = "zero"
    q = None if args.q is None else np.diag(args.q)
    j = None if args.j is None else np.diag(args.j)
    qs = "I" if q is None else _fmt(np.diag(q))
    js = "I" if j is None else _fmt(np.diag(j))
    print(f"ARC design (Eq. 21), gain units: {args.units}; A2: {a2_note}; Q = {qs}, J = {js}")
    try:
        d = design_arc(K2=args.k2, A2=a2, Q=q, J=j, units=args.units)
    except RiccatiError as exc:
        print(f"  no stabilising solution: {exc}")
        return 1
    print(f"  A2 =\n{_fmt(d.A2)}")
    print(f"  P =\n{_fmt(d.P)}")
    print(f"  eig(P) = {_fmt(np.linalg.eigvalsh(d.P))}   relative residual = {d.residual:.2e}")
    print(f"  K1 = {_fmt(d.K1)}   K2 = {_fmt(d.K2)}   K3 = {_fmt(d.K3)}   sigma = {_fmt(d.sigma)}")
    print(f"  B^T P = {_fmt(d.pb)}  (s = B^T P E; on s = 0 the error decays at "
          f"{d.pb[0] / d.pb[1]:.4g} 1/s)")
    print(f"  closed-loop poles of A1 - B K2: {_fmt(d.closed_loop_poles)} 1/s")
    if args.baselines:
        from .controllers import get_controller
        from .controllers.pid import structure_poles

        print("PID kp = 1800, ki = 150, kd = 1150, linearised closed-loop poles [1/s]:")
        for name, poles in structure_poles(1800.0, 150.0, 1150.0).items():
            print(f"  {name:11s} {_fmt(poles)}")
        print("SMC c1 = 20, c2 = 5: surface 'pd' decays at c1/c2 = 4 1/s; surface 'pid' roots "
              f"{_fmt(np.roots([1.0, 20.0, 5.0]))} 1/s")
        K = get_controller("lqr").gain()
        print(f"LQR (default weights): K = {_fmt(K)} [A/m, A s/m, A/(m s)]")
    if args.out is not None:
        from .plotting import plot_poles

        sets = {"ARC: A1 - B K2": d.closed_loop_poles}
        if args.baselines:
            sets.update({f"PID {k}": v for k, v in structure_poles(1800.0, 150.0,
                                                                    1150.0).items()})
        out = Path(args.out)
        plot_poles(sets, out / "poles.png", title=f"closed-loop poles (ARC gain units "
                                                  f"{args.units}; A2 {a2_note})")
        (out / "design.json").write_text(json.dumps(_json_safe({
            "units": args.units, "A2": d.A2, "P": d.P, "K1": d.K1, "K2": d.K2, "K3": d.K3,
            "sigma": d.sigma, "BtP": d.pb, "residual": d.residual,
            "poles": {k: {"re": np.real(v), "im": np.imag(v)} for k, v in sets.items()}}),
            indent=1))
        print(f"wrote {out / 'poles.png'}\n      {out / 'design.json'}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    print(f"maglev reproduce: PID, SMC, arc and arc-paper on Cases 1 and 2 (+ variants), "
          f"sweeps, report -> {args.out}/", file=sys.stderr)
    study = reproduce(args.out, quick=args.quick, bench=not args.no_bench)
    print(f"report: {Path(args.out) / 'report.html'} (self-contained) and report.md; "
          f"Table 2: table2.md/.csv/.json; {study.wall_s:.1f} s")
    return 0


def _delay_list(text: str) -> tuple[float, ...]:
    """``1ms`` or ``0,1ms,2ms``: one or several delays."""
    vals = tuple(_time(t) for t in text.split(",") if t.strip())
    if not vals:
        raise argparse.ArgumentTypeError(f"{text!r}: give one delay or a comma-separated list")
    return vals


def _cmd_loop(args: argparse.Namespace) -> int:
    import numpy as np

    if args.sweep is not None:
        return _loop_sweep(args)

    from .analysis import loop_model
    from .analysis.frequency import frequency_grid, loop_margins, open_loop, to_control
    from .controllers import get_controller
    from .plants import PlantModel
    from .plotting import plot_bode, plot_nyquist

    if args.scenario:
        from .scenario import load_scenario

        sc = load_scenario(args.scenario)
        plant = _linear_plant(sc.plant)
        ctrl = sc.controller(args.controller, **dict(args.param or []))
    else:
        plant = PlantModel()
        ctrl = get_controller(args.controller, **dict(args.param or []))
    T = 1.0 / args.rate
    loop = loop_model(ctrl, plant, T)
    w = frequency_grid(loop)
    out = Path(args.out)
    curves, margins, rows = {}, {}, []
    print(f"maglev loop: {args.controller} on the linearised plant ({plant.input} input), "
          f"sampled at {args.rate:g} Hz (not in the continuous model: about T/2 = "
          f"{T / 2 * 1e3:g} ms more delay); the delay exact (e^(-j w tau), no Pade)")
    print(f"{'delay':>9s} {'stable':>6s} {'PM [deg]':>9s} {'at [Hz]':>9s} {'delay margin':>13s} "
          f"{'gain factors (low, high)':>26s} {'Ms':>7s}")
    for tau in args.delay:
        m = loop_margins(loop, tau, w)
        label = f"delay {tau * 1e3:g} ms"
        curves[label] = (w, open_loop(loop, w, tau))
        margins[label] = m
        fc = m.delay_margin_frequency_rad_s / (2 * np.pi)
        hi = "inf" if not math.isfinite(m.gain_margin_high) else f"{m.gain_margin_high:.4g}"
        print(f"{tau * 1e3:7.3g}ms {('yes' if m.stable else 'NO'):>6s} "
              f"{m.phase_margin_deg:9.3f} {fc:9.4g} {m.delay_margin_s * 1e3:10.4f} ms "
              f"{f'({m.gain_margin_low:.4g}, {hi})':>26s} {m.ms:7.3f}")
        rows.append({"delay_s": tau, "stable": m.stable, "phase_margin_deg": m.phase_margin_deg,
                     "crossovers_rad_s": list(m.crossovers_rad_s),
                     "phase_margins_deg": list(m.phase_margins_deg),
                     "delay_margin_s": m.delay_margin_s,
                     "delay_margin_frequency_rad_s": m.delay_margin_frequency_rad_s,
                     "gain_factor_low": m.gain_margin_low, "gain_factor_high": m.gain_margin_high,
                     "gain_margin_low_dB": m.gain_margin_low_dB,
                     "gain_margin_high_dB": m.gain_margin_high_dB,
                     "ms": m.ms, "ms_frequency_rad_s": m.ms_frequency_rad_s})
    title = f"{args.controller}: open loop L(jw) with the exact delay"
    plot_bode(curves, out / "bode.png", title=title, margins=margins)
    plot_nyquist(curves, out / "nyquist.png", title=title, margins=margins)
    info = {"controller": args.controller, "params": ctrl.params, "rate_Hz": args.rate,
            "plant_input": plant.input, "P": loop.P, "Q": loop.Q, "notes": list(loop.notes),
            "delays": rows}
    if args.pade is not None:
        cl = to_control(ctrl, plant, period_s=T, delay_s=args.delay[0], pade_order=args.pade)
        info["python_control"] = {"note": cl.note, "loop": str(cl.loop)}
        print(f"python-control: {cl.note}")
    (out / "loop.json").write_text(json.dumps(_json_safe(info), indent=1, default=str))
    if loop.notes:
        print("linear model: " + "; ".join(loop.notes))
    print(f"wrote {out / 'bode.png'}\n      {out / 'nyquist.png'}\n      {out / 'loop.json'}")
    return 0


def _linear_plant(plant):
    """The plant the frequency-domain loop is built on: its own where its input model
    has a linearisation (ideal current source or current loop), else the same magnet
    with the ideal current source."""
    from .plants import PlantModel

    return plant if plant.input in ("current", "current_lag") else PlantModel(
        params=plant.params)


def _loop_sweep(args: argparse.Namespace) -> int:
    """``maglev loop --sweep FILE``: the frequency-domain margins of every run of a sweep
    (its drawn controller parameters, mass and constant delay), one CSV row each."""
    import csv

    import numpy as np
    from tqdm import tqdm

    from .analysis import loop_model
    from .analysis.frequency import loop_margins
    from .errors import ConfigurationError
    from .plotting import plot_loop_sweep
    from .sweep import load_sweep

    if args.scenario or args.param or args.pade is not None:
        raise ConfigurationError("--sweep takes the controller, plant and delay from the "
                                 "sweep file: drop --scenario, --param and --pade")
    sw = load_sweep(args.sweep)
    n = sw.runs if args.runs is None else args.runs
    if not 1 <= n <= 100_000:
        raise ConfigurationError(f"--runs must be an integer in [1, 100000], got {n}")
    base = sw._base()
    T = 1.0 / args.rate
    print(f"maglev loop: {n} runs of the sweep {sw.name!r} ({sw.scenario}), each loop "
          f"linearised with its drawn parameters, sampled at {args.rate:g} Hz (about T/2 = "
          f"{T / 2 * 1e3:g} ms more delay, not in the model); a run's constant delay is its "
          f"loop's delay (exact), a random or CAN delay is left out (margins at zero delay: "
          f"compare the delay margin with that model's delays); the loop is linearised about "
          f"the nominal plant, so a drawn mass offset and the delayed-state term A2 are not "
          f"in it", file=sys.stderr)
    rows, notes = [], set()
    for k in tqdm(range(n), unit="run", desc="  margins", file=sys.stderr, dynamic_ncols=True,
                  mininterval=0.5):
        drawn = sw.draw(k)
        spec = sw.build_from(drawn, base, seed=sw.seed + k)
        plant = _linear_plant(spec.plant)
        tau = spec.delay.constant_value
        row = {"run": k, "params": json.dumps(_json_safe(drawn), sort_keys=True),
               "delay_s": tau if tau is not None else float("nan")}
        try:
            loop = loop_model(spec.controller, plant, T)
            m = loop_margins(loop, tau or 0.0)
        except (MaglevError, ValueError) as exc:
            row.update(status=f"no linear model: {exc}")
            rows.append(row)
            continue
        notes.update(loop.notes)
        row.update(status="stable" if m.stable else "unstable",
                   phase_margin_deg=m.phase_margin_deg, delay_margin_s=m.delay_margin_s,
                   gain_factor_low=m.gain_margin_low, gain_factor_high=m.gain_margin_high,
                   ms=m.ms)
        rows.append(row)
    done = [r for r in rows if "ms" in r]
    if not done:
        raise ConfigurationError(f"no run of {sw.name!r} has a linear model: "
                                 f"{rows[0]['status']}")
    out = Path(args.out)
    cols = ["run", "status", "delay_s", "phase_margin_deg", "delay_margin_s",
            "gain_factor_low", "gain_factor_high", "ms", "params"]
    with (out / "loop_sweep.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in cols})
    dm = np.array([r["delay_margin_s"] for r in done])
    ms = np.array([r["ms"] for r in done])
    stable = sum(r["status"] == "stable" for r in done)

    def pct(a, q):
        f = a[np.isfinite(a)]
        return float(np.percentile(f, q)) if f.size else float("nan")

    summary = {"sweep": sw.name, "runs": n, "linearised": len(done), "stable": stable,
               "delay_margin_s": {"min": pct(dm, 0), "p5": pct(dm, 5), "p50": pct(dm, 50)},
               "ms": {"p50": pct(ms, 50), "p95": pct(ms, 95), "max": pct(ms, 100)},
               "rate_Hz": args.rate, "notes": sorted(notes)}
    (out / "loop_sweep.json").write_text(json.dumps(_json_safe(summary), indent=1))
    plot_loop_sweep(dm, ms, out / "loop_sweep.png",
                    title=f"{sw.name}: {len(done)} linearised loops of {n} runs")
    print(f"stable (linear, with each run's constant delay): {stable} of {len(done)} "
          f"linearised runs ({n - len(done)} without a linear model)")
    print(f"delay margin [ms]: min {pct(dm, 0) * 1e3:.4f}  p5 {pct(dm, 5) * 1e3:.4f}  "
          f"median {pct(dm, 50) * 1e3:.4f}")
    print(f"sensitivity peak Ms: median {pct(ms, 50):.3f}  p95 {pct(ms, 95):.3f}  "
          f"max {pct(ms, 100):.3f}")
    print(f"wrote {out / 'loop_sweep.csv'}\n      {out / 'loop_sweep.json'}\n      "
          f"{out / 'loop_sweep.png'}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from .engine.result import SimulationResult
    from .errors import ConfigurationError
    from .metrics import step_info
    from .plotting import plot_overlay

    runs = {}
    for d in args.dirs:
        p = Path(d)
        files = [p / "trajectory.parquet", p / "trajectory.csv"] if p.is_dir() else [p]
        f = next((x for x in files if x.is_file()), None)
        if f is None:
            raise ConfigurationError(f"{d}: no saved run (trajectory.parquet or trajectory.csv "
                                     f"from maglev simulate --out)")
        # a CSV's status comes from the summary.json beside it ("unknown" without one)
        r = SimulationResult.from_parquet(f) if f.suffix == ".parquet" else \
            SimulationResult.from_csv(f)
        label = p.name if p.is_dir() else p.stem
        k = 2
        while label in runs:
            label, k = f"{p.name}-{k}", k + 1
        runs[label] = r
    if len(runs) < 2:
        raise ConfigurationError("compare needs at least two saved runs")
    out = Path(args.out)
    keys = ("rise_time_s", "settling_time_s", "overshoot_percent", "undershoot_percent",
            "peak_time_s", "settling_min_m", "settling_max_m")
    rows = []
    print(f"{'run':24s} {'status':13s} {'rise':>9s} {'settling':>10s} {'overshoot':>10s} "
          f"{'error':>10s} {'peak I':>8s}   (step_info about the {args.about})")
    for label, r in runs.items():
        si = step_info(r, about=args.about)
        from .metrics import peak_current, steady_state_error

        row = {"run": label, "status": r.status, **si,
               "steady_state_error_m": steady_state_error(r), "peak_current_A": peak_current(r)}
        rows.append(row)
        print(f"{label:24s} {r.status:13s} {_fmt_s(si['rise_time_s']):>9s} "
              f"{_fmt_s(si['settling_time_s']):>10s} {si['overshoot_percent']:9.3g}% "
              f"{row['steady_state_error_m'] * 1e3:8.4g}mm {row['peak_current_A']:7.4g}A")
    plot_overlay(runs, out / "compare.png", title="maglev compare: " + ", ".join(runs))
    (out / "compare.json").write_text(json.dumps(_json_safe({"about": args.about, "runs": rows}),
                                                 indent=1))
    import csv

    with (out / "compare.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["run", "status", *keys, "peak_m",
                                           "steady_state_value_m", "steady_state_error_m",
                                           "peak_current_A"])
        w.writeheader()
        for row in rows:
            w.writerow({k: row.get(k) for k in w.fieldnames})
    print(f"wrote {out / 'compare.png'}\n      {out / 'compare.csv'}\n      "
          f"{out / 'compare.json'}")
    return 0


def _fmt_s(x: float) -> str:
    return "n/a" if x != x else ("not settled" if not math.isfinite(x) else f"{x:.4g} s")


def _cmd_margin(args: argparse.Namespace) -> int:
    import numpy as np

    from .analysis import (
        compare_with_linear,
        delay_margin,
        loop_model,
        nonlinear_critical_delay,
        rightmost_roots,
        stability_chart,
        state_delay_loop,
    )
    from .plants import PlantModel
    from .plotting import plot_roots, plot_stability_chart

    if args.scenario:
        from .scenario import load_scenario

        sc = load_scenario(args.scenario)
        plant = sc.plant
        ctrl = sc.controller(args.controller, **dict(args.param or []))
        where = f"scenario {sc.name} (its plant; the linear model leaves out A2 and f_d)"
    else:
        plant = PlantModel()
        from .controllers import get_controller

        ctrl = get_controller(args.controller, **dict(args.param or []))
        where = "the Table 1 plant"
    period = 1.0 / args.rate
    if args.delay_location == "state":
        a2 = (np.diag(args.a2) if args.a2 is not None else
              plant.state_delay.matrix if plant.state_delay.is_active else np.diag([0.3, 0.02]))
        loop = state_delay_loop(ctrl, plant, a2, period)
        what = (f"the delayed-state term A2 X(t - tau) of Eq. 17, A2 = {a2.tolist()} (default: "
                f"the scenario's, else the paper's largest draw diag(0.3, 0.02))")
    else:
        loop = loop_model(ctrl, plant, period)
        what = "delay on the measurement (= on the actuation for this single loop)"
    dm = delay_margin(loop)
    print(f"maglev margin: {ctrl.name} on {where}, {what}")
    for n in loop.notes:
        print(f"  note: {n}")
    print(f"  poles without delay: "
          f"{', '.join(f'{z.real:+.4g}{z.imag:+.4g}j' for z in loop.roots_without_delay())}")
    if not dm.stable_without_delay:
        print("  the linearised loop is unstable without delay: margin 0")
        return 1
    if not np.isfinite(dm.tau_s):
        print("  stable for every delay (no crossing frequency)")
    else:
        print(f"  linear delay margin (exact): {dm.tau_s * 1e3:.4f} ms, crossing at "
              f"{dm.omega_rad_s:.4g} rad/s ({dm.frequency_Hz:.4g} Hz)")
        print(f"  with the sampled controller's half period ({period / 2 * 1e3:g} ms): "
              f"{(dm.tau_s - period / 2) * 1e3:.4f} ms")
        for w, t in dm.crossings[1:4]:
            print(f"  further crossing: {w:.4g} rad/s at {t * 1e3:.4f} ms")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figs = []
    # the state-delay figures are named apart, so that both studies fit in one --out
    tag = ctrl.name + ("_state_delay" if args.delay_location == "state" else "")
    if np.isfinite(dm.tau_s):
        taus = np.linspace(0.0, 1.5 * dm.tau_s, 61)
        roots = rightmost_roots(loop, taus, n=4)
        p = out / f"roots_{tag}.png"
        plot_roots(taus, roots, dm, p, title=f"{ctrl.name}: rightmost roots against the delay")
        figs.append(p)
        gains = np.linspace(0.2, 3.0, 57)
        tgrid = np.linspace(0.0, 3.0 * dm.tau_s, 121)
        chart = stability_chart(loop, gains, tgrid)
        p = out / f"stability_{tag}.png"
        plot_stability_chart(gains, tgrid, chart, p,
                             title=f"{ctrl.name}: stability over loop gain and delay")
        figs.append(p)
    if not args.linear_only and np.isfinite(dm.tau_s) and args.delay_location == "measurement":
        window = math.ceil(max(1.0, 3.0 / max(dm.frequency_Hz, 1e-3)) * 10) / 10  # 0.1 s grid
        from tqdm import tqdm

        # bisection steps from the first bracket to 50 us: a few more if the guess is low
        steps = 2 + max(1, math.ceil(math.log2(1.2 * dm.tau_s / 5e-5)))
        with tqdm(total=steps, unit="run", desc="  nonlinear bisection", file=sys.stderr,
                  dynamic_ncols=True, mininterval=0.2) as bar:
            def seen(o, lo, hi):
                if bar.n + 1 > bar.total:
                    bar.total = bar.n + 1
                bar.set_postfix_str(f"{o.delay_s * 1e3:.3f} ms {o.kind}; bracket "
                                    f"[{lo * 1e3:.3f}, {hi * 1e3:.3f}] ms", refresh=False)
                bar.update(1)

            cd = nonlinear_critical_delay(ctrl, plant, tau_hi_s=1.2 * dm.tau_s,
                                          window_s=window, duration_s=3 * window + 0.5,
                                          controller_rate_Hz=args.rate, progress=seen)
        at = cd.at
        desc = (f"sustained oscillation, amplitude {cd.amplitude_m * 1e6:.3g} µm at "
                f"{cd.frequency_Hz:.3g} Hz" if cd.mode == "oscillating"
                else f"levitation lost ({at.status})")
        print(f"  nonlinear critical delay: {cd.tau_s * 1e3:.4f} ms (stable at "
              f"{cd.lower_s * 1e3:.4f} ms): {desc}")
        ratio, why = compare_with_linear(cd, dm.tau_s, dm.frequency_Hz, period,
                                         tuple(loop.notes))
        if not cd.monotone:
            print("  warning: stability was not monotone in the delay: tested "
                  + ", ".join(f"{v * 1e3:.4f}" for v in cd.violations)
                  + " ms contradict the bracket")
        print(f"  nonlinear / linear (with T/2): {ratio:.3f} — {why}")
    for p in figs:
        print(f"wrote {p}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .plotting import plot_sweep_failures, plot_sweep_histograms
    from .sweep import SweepError, SweepStore, load_sweep, run_sweep, summarize, write_runs_csv

    sw = load_sweep(args.file)
    if args.runs is not None:
        from dataclasses import replace

        if not 1 <= args.runs <= 10_000_000:
            raise SweepError(f"--runs must be an integer in [1, 10000000], got {args.runs}")
        sw = replace(sw, runs=args.runs)
    out = Path(args.out)
    print(f"maglev sweep: {sw.name!r}, {sw.runs} runs of {sw.scenario} "
          f"({sw.controller or 'scenario controller'}), executor {args.executor}"
          + (" (resuming)" if args.resume else ""), file=sys.stderr)
    t0 = time.perf_counter()
    path = run_sweep(sw, out, resume=args.resume, executor=args.executor,
                     workers=args.workers, scheduler=args.scheduler,
                     block_size=args.block_size)
    wall = time.perf_counter() - t0
    store = SweepStore(path, sw, resume=True)  # read in streaming form from here on
    try:
        s = summarize(store.iter_rows())
        lo, hi = s["failure_ci95"]
        print(f"runs: {s['runs']}; failures: {s['failures']} -> probability "
              f"{s['failure_probability']:.4f} (95 % CI {lo:.4f} .. {hi:.4f}); {wall:.1f} s")
        for k, st in s["metrics"].items():
            if st.get("n"):
                print(f"  {k:22s} mean {st['mean']:.4g}  p50 {st['p50']:.4g}  "
                      f"p95 {st['p95']:.4g}  max {st['max']:.4g}")
        (out / "summary.json").write_text(json.dumps(_json_safe(dict(s, wall_s=wall,
                                                                     sweep=sw.name)), indent=2))
        write_runs_csv(store.iter_rows, out / "runs.csv")
        ranges = {k: (st["min"], st["max"]) for k, st in s["metrics"].items() if st.get("n")}
        plot_sweep_histograms(store.iter_rows(), out / "histograms.png", title=sw.name,
                              ranges=ranges)
        plot_sweep_failures(store.iter_rows(), out / "failures.png",
                            title=f"{sw.name}: failures", total=s["runs"])
    finally:
        store.close()
    print(f"wrote {path}\n      {out / 'runs.csv'}\n      {out / 'summary.json'}\n      "
          f"{out / 'histograms.png'}\n      {out / 'failures.png'}")
    return 0


def _num(v: float | None, fmt: str = ".3g") -> str:
    from .report import fmt_or_na

    return fmt_or_na(v, fmt)


def _cmd_tune(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .tune import load_spec, tune

    spec = load_spec(args.file)
    over = {k: v for k, v in (("generations", args.generations), ("population", args.population),
                              ("draws", args.draws), ("held_out_runs", args.held_out))
            if v is not None}
    if over:  # validated as the file's own values are (ranges, held-out disjointness)
        spec = spec.with_overrides(**over)
    if args.no_bench:
        spec = replace(spec, bench_s=0.0)
    out = Path(args.out)
    print(f"maglev tune: {spec.name!r} ({spec.controller}; our design, not the paper's) -> "
          f"{out}" + (" (resuming)" if args.resume else ""), file=sys.stderr)
    res = tune(spec, out, resume=args.resume)
    b = res.best
    print(f"best cost {b.cost:.4g} ({spec.objective} {b.objective:.4g}, violation "
          f"{b.violation:.3g}); requirements held in {b.held} of {b.runs} tuning runs")
    print("tuned: " + ", ".join(f"{k} = {v:.6g}" for k, v in b.values.items()))
    dm = b.delay_margin_s
    need = spec.min_delay_margin_s
    req = (f" (required >= {need * 1e3:g} ms: {'held' if dm >= need else 'NOT held'})"
           if need > 0 else "")
    print((f"exact linear delay margin: {dm * 1e3:.3f} ms" if math.isfinite(dm) else
           f"exact linear delay margin: {dm}") + req)
    if res.held_out:
        h = res.held_out
        lo, hi = h["interval95"]
        print(f"held-out check: {h['failures']} of {h['runs']} fresh runs miss a requirement "
              f"({h['failure_rate'] * 100:.2f} %, 95 % interval {lo * 100:.2f} .. "
              f"{hi * 100:.2f} %)")
        for name, c in h["cases"].items():
            miss = ", ".join(f"{k} {n}" for k, n in c["not_held_by_requirement"].items())
            print(f"  {name:20s} {c['failures']:5d} of {c['runs']}" + (f"  ({miss})" if miss
                                                                       else ""))
    if res.bench:
        bb = res.bench
        print("bench: " + (f"{bb['status']} over {bb['duration_s']:g} s at "
                           f"{bb['rate_Hz']:g} Hz, bus load {bb['bus_load']:g}; settling "
                           f"{bb['settling_time_s']:.3g} s, error "
                           f"{bb['steady_state_error_m'] * 1e3:.4f} mm" if "status" in bb
                           else f"not run: {bb.get('error')}"))
    print(f"wrote {out / 'tune.json'}\n      {out / 'tuned.toml'} (maglev simulate "
          f"--scenario {out / 'tuned.toml'})\n      {out / 'tune.png'}\n      "
          f"{out / 'tune.sqlite'} (--resume continues it)")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import BenchConfig, assemble, run_bench
    from .errors import ConfigurationError

    if args.assemble is not None:  # a run whose supervisor died: its nodes' logs
        out = Path(args.assemble)
        raw = out / "raw"
        if not (raw / "config.json").is_file():
            raise ConfigurationError(f"{out} holds no bench run to assemble (no "
                                     f"{raw / 'config.json'})")
        res = assemble(raw)
        res.write(out)
        args.out = str(out)
        print(f"maglev bench: assembled the run in {raw}/ from what its nodes wrote",
              file=sys.stderr)
        return _bench_report(res, res.config, args)
    lo, hi = args.extra_delay
    cfg = BenchConfig(
        controller=args.controller, controller_params=dict(args.param or []),
        duration_s=args.duration, rate_Hz=args.rate, interface=args.interface,
        channel=args.channel, bitrate=int(args.bitrate), port=args.port,
        extra_delay_s=lo, extra_delay_max_s=hi,
        bus_load=args.bus_load, background_frames=not args.no_background_frames,
        mass_offset_kg=args.mass_offset, gap_noise_m=args.gap_noise,
        watchdog_s=args.watchdog, spin_s=args.spin, seed=args.seed, live=not args.quiet,
        nodes=args.nodes, scheduling=args.scheduling, controller_impl=args.controller_impl)
    where = ("threads of one process" if not cfg.cross_process else
             "two processes" if cfg.nodes == "both" else f"the {cfg.nodes} node alone")
    print(f"maglev bench: {cfg.controller} at {cfg.rate_Hz:g} Hz for {cfg.duration_s:g} s over "
          f"{cfg.interface} ({where}); watchdog {cfg.watchdog_s * 1e3:g} ms -> {args.out}/",
          file=sys.stderr)
    try:
        res = run_bench(cfg, args.out)
    except KeyboardInterrupt:
        print(f"maglev bench: interrupted; the data recorded so far is in {args.out}/",
              file=sys.stderr)
        return 130
    return _bench_report(res, cfg, args)


def _bench_report(res, cfg, args: argparse.Namespace) -> int:
    import json

    from .bench import compare_offline, replay_offline
    from .plotting import plot_bench

    t = res.timing

    def ms(d, k):
        v = d.get(k)
        return f"{v * 1e3:.3f}" if v is not None else "n/a"

    print(f"status: {res.run.message}")
    print(f"control rate: {t['achieved_rate_Hz']:.1f} Hz achieved (nominal {cfg.rate_Hz:g}); "
          f"missed deadlines {t['missed_deadlines']}, skipped ticks {t['skipped_ticks']}")
    for key, label in (("tick_jitter", "tick jitter"), ("period", "control period"),
                       ("sensor_latency", "sensor latency"),
                       ("measurement_age", "measurement age"),
                       ("actuation_latency", "actuation latency"),
                       ("loop_latency", "sensor-to-actuation")):
        d = t[key]
        if d.get("n"):
            print(f"  {label:20s} median {ms(d, 'median')} ms  p99 {ms(d, 'p99')} ms  "
                  f"max {ms(d, 'max')} ms  std {ms(d, 'std')} ms  (n={d['n']})")
    print(f"  lost frames: sensor {t['lost_sensor_frames']}, command "
          f"{t['lost_command_frames']}")
    sched = {n: st.get("scheduling") for n, st in res.node_status.items() if st.get("scheduling")}
    if sched:
        print("  scheduling: " + ", ".join(f"{n} {v}" for n, v in sched.items()))
    for w in res.warnings():
        print(f"  warning: {w}")
    if not args.no_replay and cfg.nodes == "both" and res.run.time.size > 2 and res.ticks:
        off = replay_offline(res)
        cmp = compare_offline(res, off)
        plot_bench(res, Path(args.out) / "bench_vs_offline.png", offline=off)
        off.to_csv(Path(args.out) / "offline_replay.csv")
        (Path(args.out) / "bench_vs_offline.json").write_text(json.dumps(cmp, indent=1))
        print(f"offline replay of the recorded latency trace: {off.message}; gap differs by "
              f"{_num(cmp['gap_rms_diff_um'])} µm RMS, {_num(cmp['gap_max_diff_um'])} µm at "
              f"most ({_num(cmp['gap_max_diff_pct_of_lift'], '.2g')} % of the lift), "
              f"{_num(cmp['gap_rms_diff_after_settle_um'])} µm RMS after "
              f"{cmp['settle_after_s']:g} s")
    out = Path(args.out)
    written = {Path(f).resolve() for f in res.files.values()}
    written |= {f.resolve() for f in out.glob("*") if f.is_file()}  # the replay's too
    raw = out / "raw"
    n_raw = sum(1 for f in raw.glob("*") if f.is_file()) if raw.is_dir() else 0
    print(f"files in {out}/: {', '.join(sorted(f.name for f in written))}"
          + (f"; raw/: {n_raw} node logs" if n_raw else ""))
    return 0 if res.run.status == "completed" else 1


def _cmd_guideway(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from .errors import ConfigurationError
    from .guideway import CASES, GirderModel, static_deflection_exact
    from .guideway.study import (
        critical_gain,
        delay_margins,
        dominant,
        parameter_map,
        stability_map,
    )
    from .plotting import (
        plot_guideway_eigenvalues,
        plot_guideway_map,
        plot_guideway_margins,
        plot_guideway_param_maps,
    )

    scen = None
    if args.action == "scenario":
        from .guideway.scenario import load_guideway_scenario

        if not args.scenario:
            raise ConfigurationError("guideway scenario: name the file with --scenario "
                                     "(or a shipped name: li2015-two-point, li2015-ride, "
                                     "four-point-bogie)")
        scen = load_guideway_scenario(args.scenario)
        base = scen.case
    elif args.scenario:
        raise ConfigurationError("--scenario goes with the action 'scenario'")
    else:
        base = CASES[args.case].with_(n_modes=args.modes, velocity=args.velocity,
                                      **({"f1_Hz": args.f1} if args.f1 is not None else {}))
    if args.law == "current-observer" and args.velocity == "gap":
        raise ConfigurationError("--law current-observer reads the magnets' accelerometers; "
                                 "--velocity gap names a rate: use one")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    what = ({"eig", "margin", "map", "run", "ride", "fryba"} if args.action == "all"
            else {args.action})
    if args.velocity == "gap" and what & {"ride", "fryba"}:
        if args.action != "all":
            raise ConfigurationError(f"guideway {args.action}: a moving unit reads the "
                                     f"magnet's velocity; --velocity gap is for a unit at rest")
        what -= {"ride", "fryba"}
        print("  note: --velocity gap: ride and fryba (moving units) left out", file=sys.stderr)
    m0 = GirderModel(base)
    g, u = base.girder, base.unit
    eq = m0.equilibrium()
    exact = static_deflection_exact(g.span_m, g.bending_stiffness_Nm2, eq.load_N,
                                    u.positions_m, u.positions_m)
    report: dict = {"case": {**m0.describe(), "name": args.case if scen is None else
                             scen.data.get("case", "li2015-two-point")}, "interpretation": {
        "delay": "the same delay on every point's measurement (gap and the velocity k_d "
                 "multiplies); the chopper's current loop acts on the undelayed current",
        "velocity_feedback": base.controller.velocity,
        "rigid": "the girder states removed (w = 0)",
        "law": args.law + (" (gap LPF 80 us, second-order observer 400 pi rad/s fusing the "
                           "gap with the magnet's accelerometer)"
                           if args.law == "current-observer" else " (the magnet's velocity "
                           "measured exactly)"),
        "bus": (f"one CAN bus at load {args.bus_load:g} carrying every point's sensor frame"
                if args.bus_load else "no bus")}}
    report["equilibrium"] = {"load_N": eq.load_N.tolist(), "current_A": eq.current_A.tolist(),
                             "deflection_mm": (eq.deflection_m * 1e3).tolist(),
                             "deflection_exact_mm": (exact * 1e3).tolist(),
                             "truncation_um": ((eq.deflection_m - exact) * 1e6).tolist()}
    print(f"maglev guideway: {m0.describe()['model']} ({report['case']['name']}), "
          f"{g.span_m:g} m span, "
          f"f1 = {g.frequencies_Hz[0]:.4g} Hz, {g.n_modes} mode(s), k_d on the "
          f"{base.controller.velocity} velocity")
    print(f"  source: {base.source}")

    def per_point(v, fmt):
        v = np.asarray(v)
        return (format(v[0], fmt) if np.ptp(v) <= 1e-12 * max(1.0, abs(v[0])) else
                "[" + ", ".join(format(x, fmt) for x in v) + "]")

    print(f"  equilibrium: {per_point(eq.load_N, '.4f')} N and "
          f"{per_point(eq.current_A, '.5f')} A per point; girder "
          f"{per_point(eq.deflection_m * 1e3, '.6f')} mm under the magnets (exact beam "
          f"{per_point(exact * 1e3, '.6f')} mm: {g.n_modes} mode(s) cost "
          f"{per_point((eq.deflection_m - exact) * 1e6, '+.3f')} µm)")
    figs = []
    if "eig" in what:
        eigs, rows = {}, []
        for kI in args.k_I:
            m = GirderModel(base.with_(k_I_V_A=kI))
            ev = {"rigid": m.rigid().eigenvalues(), "flexible": m.eigenvalues()}
            eigs[kI] = ev
            dr, df = dominant(m.rigid()), dominant(m)
            rows.append({"k_I_V_A": kI, "rigid": [[z.real, z.imag] for z in ev["rigid"]],
                         "flexible": [[z.real, z.imag] for z in ev["flexible"]],
                         "rigid_dominant": [dr.alpha_1_s, dr.frequency_Hz, dr.kind],
                         "flexible_dominant": [df.alpha_1_s, df.frequency_Hz, df.kind]})
            print(f"  k_I = {kI:g} V/A: rigid {dr.alpha_1_s:+.8f} 1/s at "
                  f"{dr.frequency_Hz:.4f} Hz ({dr.kind}); flexible {df.alpha_1_s:+.8f} 1/s "
                  f"at {df.frequency_Hz:.4f} Hz ({df.kind})")
            for name in ("rigid", "flexible"):
                txt = ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in ev[name]
                                if z.imag >= 0)
                print(f"    {name:8s} eigenvalues [1/s, rad/s]: {txt}")
        report["eigenvalues"] = rows
        kc = critical_gain(base)
        report["critical_k_I_V_A"] = kc
        print(f"  critical k_I on this girder: {kc:.4f} V/A (self-excited below)")
        p = out / "eigenvalues.png"
        plot_guideway_eigenvalues(eigs, p)
        figs.append(p)
    if "margin" in what:
        pairs = delay_margins(base, args.margin_k_I)
        rows = []
        for pr in pairs:
            rows.append({"k_I_V_A": pr.k_I_V_A, "rigid_ms": pr.rigid.tau_s * 1e3,
                         "rigid_Hz": pr.rigid.frequency_Hz,
                         "flexible_ms": pr.flexible.tau_s * 1e3,
                         "flexible_Hz": pr.flexible.frequency_Hz,
                         "flexible_stable_without_delay": pr.flexible.stable_without_delay})
            fl = (f"{pr.flexible.tau_s * 1e3:.4f} ms at {pr.flexible.frequency_Hz:.3f} Hz"
                  if pr.flexible.stable_without_delay else "0 (unstable without delay)")
            print(f"  exact delay margin at k_I = {pr.k_I_V_A:g} V/A: rigid "
                  f"{pr.rigid.tau_s * 1e3:.4f} ms at {pr.rigid.frequency_Hz:.3f} Hz; "
                  f"flexible {fl}")
        report["delay_margins"] = rows
        with open(out / "delay_margins.csv", "w") as f:
            f.write("k_I_V_A,rigid_ms,rigid_Hz,flexible_ms,flexible_Hz\n")
            for r in rows:
                f.write(f"{r['k_I_V_A']},{r['rigid_ms']},{r['rigid_Hz']},{r['flexible_ms']},"
                        f"{r['flexible_Hz']}\n")
        grid = np.linspace(40.0, 200.0, 33)
        curve = delay_margins(base, grid)
        p = out / "delay_margins.png"
        plot_guideway_margins(grid, [c.rigid.tau_s for c in curve],
                              [c.flexible.tau_s for c in curve], p)
        figs.append(p)
    if "map" in what:
        f1s = np.linspace(3.0, 15.0, 13)
        crit = [critical_gain(base.with_(f1_Hz=float(f))) for f in f1s]
        report["critical_k_I_vs_f1"] = {"f1_Hz": f1s.tolist(), "k_I_V_A": crit}
        print("  critical k_I over the girder's first frequency: " + ", ".join(
            f"{f:g} Hz: {k:.2f}" for f, k in zip(f1s, crit, strict=True)) + " V/A")
        smap = stability_map(base, np.linspace(20.0, 200.0, 61), np.linspace(3.0, 15.0, 49))
        with open(out / "critical_k_I_vs_f1.csv", "w") as f:
            f.write("f1_Hz,critical_k_I_V_A\n")
            for a, b in zip(f1s, crit, strict=True):
                f.write(f"{a},{b}\n")
        p = out / "stability_map.png"
        plot_guideway_map(smap, (f1s, crit), p)
        figs.append(p)
        # (k_p, k_d) x f1 at the case's k_I, and k_I x delay: how stability is lost
        f1m = np.linspace(3.0, 15.0, 25)
        kp0, kd0 = base.controller.k_p_A_m, base.controller.k_d_As_m
        maps = [parameter_map(base, ("f1_Hz", f1m), ("k_p_A_m", np.linspace(0.2, 2.4, 23) * kp0)),
                parameter_map(base, ("f1_Hz", f1m), ("k_d_As_m", np.linspace(0.1, 3.0, 24) * kd0)),
                parameter_map(base, ("delay_s", np.linspace(0.0, 2.0e-3, 21)),
                              ("k_I_V_A", np.linspace(40.0, 200.0, 17)))]
        kIm = np.linspace(40.0, 200.0, 33)
        mcurve = delay_margins(base, kIm)
        p = out / "stability_maps.png"
        plot_guideway_param_maps(maps, p, margins=(kIm, [c.rigid.tau_s for c in mcurve],
                                                   [c.flexible.tau_s for c in mcurve]),
                                 title=f"{args.case}: hatched divergent, other red Hopf "
                                       f"(self-excited); k_I = {base.controller.k_I_V_A:g} V/A "
                                       f"in the gain maps")
        figs.append(p)
        losses = []
        for mp in maps:
            unstable = mp["kind"] > 0
            hopf = mp["kind"] == 1
            losses.append({"x": mp["x_name"], "y": mp["y_name"],
                           "points": int(mp["kind"].size), "unstable": int(unstable.sum()),
                           "hopf": int(hopf.sum()), "divergent": int((mp["kind"] == 2).sum()),
                           "hopf_frequency_Hz": ([float(np.min(mp["frequency_Hz"][hopf])),
                                                  float(np.max(mp["frequency_Hz"][hopf]))]
                                                 if hopf.any() else None)})
            print(f"  map {mp['y_name']} x {mp['x_name']}: {losses[-1]['unstable']} of "
                  f"{losses[-1]['points']} points unstable ({losses[-1]['hopf']} Hopf"
                  + (f" at {losses[-1]['hopf_frequency_Hz'][0]:.1f}.."
                     f"{losses[-1]['hopf_frequency_Hz'][1]:.1f} Hz" if hopf.any() else "")
                  + f", {losses[-1]['divergent']} divergent)")
            name = f"map_{mp['y_name']}_vs_{mp['x_name']}.csv"
            with open(out / name, "w") as f:
                f.write(f"{mp['y_name']},{mp['x_name']},alpha_1_s,frequency_Hz,kind\n")
                for a, yy in enumerate(mp["y"]):
                    for b, xx in enumerate(mp["x"]):
                        f.write(f"{yy},{xx},{mp['alpha_1_s'][a, b]},{mp['frequency_Hz'][a, b]},"
                                f"{mp['kind'][a, b]}\n")
        report["stability_maps"] = losses
    if "run" in what:
        figs += _guideway_run(args, base, report, out)
    if "ride" in what:
        figs += _guideway_ride(args, base, report, out)
    if "fryba" in what:
        figs += _guideway_fryba(base, report, out)
    if scen is not None:
        report["interpretation"].update(law=scen.describe()["law"], bus=str(
            scen.data.get("delay", {"model": "none"})))
        figs += _guideway_scenario(scen, report, out)
    (out / "guideway.json").write_text(json.dumps(report, indent=1, default=float))
    from .report import write_guideway_report

    written = write_guideway_report(out, report, figs)
    for p in [*figs, out / "guideway.json", *written]:
        print(f"wrote {p}")
    return 0


def _guideway_law(args: argparse.Namespace, case):
    """The per-point law, the plant's second channel and the measurement delay that
    ``--law``, ``--bus-load`` and ``--delay`` ask for."""
    from .canbus import CanBusDelay
    from .controllers import get_controller
    from .errors import ConfigurationError
    from .guideway import current_pd_for

    if args.law == "current-observer":
        c = case.controller
        law = get_controller("current-observer", k_p_A_per_m=c.k_p_A_m,
                             k_d_A_s_per_m=c.k_d_As_m, velocity_source="acceleration")
        channel = "acceleration"
    else:
        law, channel = current_pd_for(case), "rate"
    if args.bus_load and args.delay:
        raise ConfigurationError("--bus-load (a CAN bus's delays) and --delay (a constant "
                                 "one) both set the measurement delay: give one")
    delay = CanBusDelay(load=args.bus_load, shared_bus=True) if args.bus_load else args.delay
    return law, channel, delay


def _delay_words(args: argparse.Namespace) -> str:
    return (f"one CAN bus at {args.bus_load:g} load for every point's frame" if args.bus_load
            else f"measurement delay {args.delay * 1e3:g} ms")


def _guideway_run(args: argparse.Namespace, base, report: dict, out: Path) -> list[Path]:
    """``maglev guideway run``: the vehicle in the compiled engine on the girder and on a
    rigid guideway, from a push on the rear magnet."""
    import numpy as np

    from .analysis import rightmost_roots_ss
    from .engine.api import RunSpec, TimeGrid, simulate_batch
    from .guideway import GirderPlant
    from .guideway.comfort import fra_1994, sperling_wz, weighted_rms
    from .guideway.study import envelope_fit
    from .plotting import plot_guideway_energy, plot_guideway_run

    kI = args.k_I[0]
    case = base.with_(k_I_V_A=kI)
    law, channel, delay = _guideway_law(args, case)
    grid = TimeGrid(duration_s=args.duration, dt_s=1e-5, controller_rate_Hz=args.rate)
    specs = []
    for flexible in (True, False):
        plant = GirderPlant(case, flexible=flexible, second_channel=channel)
        x0 = plant.initial_state()
        x0[0] += args.push
        specs.append(RunSpec(controller=law, plant=plant,
                             initial_state=plant.check_initial_state(x0), delay=delay,
                             seed=args.seed))
    print(f"  run: k_I = {kI:g} V/A, {args.duration:g} s at dt 10 us, {args.law} at "
          f"{args.rate:g} Hz, {_delay_words(args)}, rear magnet pushed "
          f"{args.push * 1e6:g} µm (compiled engine, both guideways)")
    flex, rigid = simulate_batch(specs, grid)
    plant = specs[0].plant
    model = plant.model()
    J, D, P = case.girder.n_modes, model.n_dof, model.n_points
    mid = np.sin(np.arange(1, J + 1) * np.pi / 2)
    st = flex.states
    midspan = st[:, 2 * D:2 * D + J] @ mid
    comparable = args.law == "current-pd" and not args.bus_load
    n = model.n_state
    signal = st[:, 2 * D]  # the girder's first mode
    if comparable:
        A0, A1 = model.delay_split()
        tau = args.delay + 0.5 / args.rate
        root = rightmost_roots_ss(A0, A1, tau, k=1)[0]
        # the root's own mode: the run projected on the left null vector of
        # s I - A0 - A1 exp(-s tau) (other modes fall out of the fit)
        Ms = root * np.eye(n) - A0 - A1 * np.exp(-root * tau)
        u = np.linalg.svd(Ms)[0][:, -1]
        signal = np.real((st[:, :n] - model.equilibrium_state()) @ np.conj(u))
    else:
        root = complex("nan")
    growth, freq = envelope_fit(flex.time, signal, after_s=min(1.0, 0.2 * flex.t_end))
    flow = model.energy_flow(st)
    half = flex.time > 0.5 * flex.t_end
    a_up = -model.body_acceleration(st)
    comfort = {"sperling_wz": sperling_wz(flex.time, a_up),
               "iso2631_aw_m_s2": weighted_rms(flex.time, a_up)}
    fra = fra_1994(a_up)
    d0 = case.unit.nominal_gap_m
    lin = (f"of the run projected on the mode of the linear loop's rightmost root, against "
           f"that root {root.real:+.4f} 1/s at {abs(root.imag) / (2 * np.pi):.4f} Hz (delay "
           f"+ half a control period)" if comparable else "of the girder's first mode (the "
           "linear model has neither the observer nor the bus: no linear root to compare)")
    text = (f"Girder: {flex.status} at t = {flex.t_end:.3g} s; envelope growth {growth:+.4f} "
            f"1/s at {freq:.4f} Hz {lin}. Rigid guideway: {rigid.status}, gap within "
            f"{np.max(np.abs(rigid.gap[-100:] - d0)) * 1e6:.3g} µm of {d0 * 1e3:g} mm at "
            f"the end. "
            f"Energy audit over the second half: input {np.mean(flow.input_W[half]):.4g} W "
            f"against girder damping {np.mean(flow.damping_W[half]):.4g} W. Car body: "
            f"Sperling Wz {comfort['sperling_wz']:.3f}, ISO 2631 a_w "
            f"{comfort['iso2631_aw_m_s2']:.4g} m/s^2, FRA 1994 "
            f"{'held' if fra.holds else 'NOT held'} (peaks +{fra.peak_up_g:.3g} g / "
            f"-{fra.peak_down_g:.3g} g).")
    print("  " + text)
    report["run"] = {"k_I_V_A": kI, "law": args.law, "delay": _delay_words(args),
                     "status": flex.status, "t_end_s": flex.t_end,
                     "growth_1_s": growth, "frequency_Hz": freq,
                     "linear_root": [root.real, root.imag], "rigid_status": rigid.status,
                     "mean_input_W": float(np.mean(flow.input_W[half])),
                     "mean_damping_W": float(np.mean(flow.damping_W[half])),
                     **comfort, "fra_1994": {"peak_up_g": fra.peak_up_g,
                                             "peak_down_g": fra.peak_down_g,
                                             "holds": fra.holds},
                     "text": text}
    step = max(1, flex.time.size // 20000)
    gaps = np.asarray(flex.gap).reshape(flex.time.size, -1)
    cur = np.asarray(flex.current).reshape(flex.time.size, -1)
    cols = np.column_stack([flex.time, gaps, midspan, cur, -a_up])[::step]
    head = ",".join(["time_s", *(f"gap{j + 1}_m" for j in range(P)), "midspan_m",
                     *(f"current{j + 1}_A" for j in range(P)), "body_acc_down_m_s2"])
    np.savetxt(out / "run.csv", cols, delimiter=",", header=head, comments="")
    p1, p2 = out / "run.png", out / "energy.png"
    n = min(rigid.time.size, flex.time.size)
    plot_guideway_run(flex.time[:n:step], flex.gap[:n:step], midspan[:n:step],
                      flex.current[:n:step], p1, rigid_gaps=rigid.gap[:n:step],
                      title=f"{args.case}, k_I = {kI:g} V/A, {args.law}, {_delay_words(args)}",
                      nominal_gap_m=d0)
    plot_guideway_energy(flex.time[::step], type(flow)(*(a[::step] for a in (
        flow.girder_J, flow.input_W, flow.external_W, flow.damping_W))), p2)
    print(f"wrote {out / 'run.csv'}")
    return [p1, p2]


def _guideway_ride(args: argparse.Namespace, base, report: dict, out: Path) -> list[Path]:
    """``maglev guideway ride``: the vehicle crossing spans at speed on a rough track, on
    the girder and on a rigid guideway; the car body's ride comfort."""
    import numpy as np

    from .engine.api import RunSpec, TimeGrid, simulate_batch
    from .guideway import GirderPlant
    from .guideway.comfort import fra_1994, sperling_wz, weighted_rms
    from .guideway.irregularity import synthesize
    from .plotting import plot_guideway_ride

    case = base.with_(k_I_V_A=args.ride_k_I)
    law, channel, delay = _guideway_law(args, case)
    V, K = args.speed, args.spans
    L = case.girder.span_m
    sep = case.unit.positions_m[-1] - case.unit.positions_m[0]
    duration = round((K * L + sep + 2.0) / V, 3)
    # wavelengths 1-80 m (the German spectrum's band of interest), components on 0.01 rad/m
    prof = synthesize(2 * np.pi / 80.0, 2 * np.pi / 1.0, 0.01, level=args.level,
                      scale=args.scale, seed=args.seed)
    grid = TimeGrid(duration_s=duration, dt_s=1e-5, controller_rate_Hz=args.rate)
    specs = [RunSpec(controller=law, plant=GirderPlant(
        case, flexible=f, speed_m_s=V, spans=K, profile=prof, max_duration_s=duration + 0.1,
        second_channel=channel), delay=delay, seed=args.seed) for f in (True, False)]
    print(f"  ride: k_I = {args.ride_k_I:g} V/A at {V:g} m/s over {K} span(s) of {L:g} m, "
          f"{args.level} track x{args.scale:g} (seed {args.seed}), {args.law}, "
          f"{_delay_words(args)}: {duration:g} s")
    flex, rigid = simulate_batch(specs, grid)
    model = specs[0].plant.model()
    rows = {}
    accs = {}
    for name, r in (("girder", flex), ("rigid", rigid)):
        a_up = -model.body_acceleration(r.states)
        accs[name] = a_up
        fra = fra_1994(a_up)
        rows[name] = {"status": r.status, "sperling_wz": sperling_wz(r.time, a_up),
                      "iso2631_aw_m_s2": weighted_rms(r.time, a_up),
                      "fra_peak_up_g": fra.peak_up_g, "fra_peak_down_g": fra.peak_down_g,
                      "fra_holds": fra.holds,
                      "gap_range_mm": [float(np.min(r.gap) * 1e3), float(np.max(r.gap) * 1e3)]}
        print(f"    {name:6s}: {r.status}; Sperling Wz {rows[name]['sperling_wz']:.3f}, ISO "
              f"2631 a_w {rows[name]['iso2631_aw_m_s2']:.4g} m/s^2, FRA 1994 "
              f"{'held' if fra.holds else 'NOT held'} (+{fra.peak_up_g:.3g} g / "
              f"-{fra.peak_down_g:.3g} g); gaps {rows[name]['gap_range_mm'][0]:.3f}.."
              f"{rows[name]['gap_range_mm'][1]:.3f} mm")
    report["ride"] = {"k_I_V_A": args.ride_k_I, "speed_m_s": V, "spans": K,
                      "profile": prof.description, "delay": _delay_words(args),
                      "law": args.law, **rows}
    p = out / "ride.png"
    plot_guideway_ride(flex.time, accs, flex.gap, rigid.gap, p,
                       title=f"{V:g} m/s, {args.level} track, k_I = {args.ride_k_I:g} V/A")
    return [p]


def _guideway_scenario(scen, report: dict, out: Path) -> list[Path]:
    """``maglev guideway scenario``: the scenario file's run, its gaps, the girder and the
    car body's ride."""
    import numpy as np

    from .engine.api import simulate_batch
    from .guideway.comfort import fra_1994, sperling_wz, weighted_rms
    from .plotting import plot_guideway_run

    spec, grid = scen.run_spec(), scen.grid()
    print(f"  scenario {scen.name}: {scen.title} ({grid.duration_s:g} s)")
    r = simulate_batch([spec], grid)[0]
    model = spec.plant.model()
    D, J, P = model.n_dof, scen.case.girder.n_modes, model.n_points
    st = r.states
    mid = np.sin(np.arange(1, J + 1) * np.pi / 2)
    midspan = st[:, 2 * D:2 * D + J] @ mid
    a_up = -model.body_acceleration(st)
    gaps = np.asarray(r.gap).reshape(r.time.size, -1)
    fra = fra_1994(a_up)
    row = {"name": scen.name, "title": scen.title, "status": r.status, "t_end_s": r.t_end,
           "gap_range_mm": [float(gaps.min() * 1e3), float(gaps.max() * 1e3)],
           "sperling_wz": sperling_wz(r.time, a_up),
           "iso2631_aw_m_s2": weighted_rms(r.time, a_up),
           "fra_1994": {"peak_up_g": fra.peak_up_g, "peak_down_g": fra.peak_down_g,
                        "holds": fra.holds},
           "delay": r.meta.get("delay"), "file": scen.path}
    row["text"] = (f"{r.status} at t = {r.t_end:.4g} s; gaps {row['gap_range_mm'][0]:.4f}.."
                   f"{row['gap_range_mm'][1]:.4f} mm; car body Sperling Wz "
                   f"{row['sperling_wz']:.3f}, ISO 2631 a_w {row['iso2631_aw_m_s2']:.4g} m/s^2, "
                   f"FRA 1994 {'held' if fra.holds else 'NOT held'}")
    print("  " + row["text"])
    report["scenario"] = row
    cur = np.asarray(r.current).reshape(r.time.size, -1)
    step = max(1, r.time.size // 20000)
    head = ",".join(["time_s", *(f"gap{j + 1}_m" for j in range(P)), "midspan_m",
                     *(f"current{j + 1}_A" for j in range(P)), "body_acc_up_m_s2"])
    np.savetxt(out / "scenario.csv", np.column_stack([r.time, gaps, midspan, cur, a_up])[::step],
               delimiter=",", header=head, comments="")
    print(f"wrote {out / 'scenario.csv'}")
    p = out / "scenario.png"
    plot_guideway_run(r.time[::step], gaps[::step], midspan[::step], cur[::step], p,
                      title=scen.title, nominal_gap_m=scen.case.unit.nominal_gap_m)
    return [p]


def _guideway_fryba(base, report: dict, out: Path) -> list[Path]:
    """``maglev guideway fryba``: the girder alone under a constant force crossing the
    span (the magnets' force off): the dynamic amplification of mid-span deflection over
    the speed parameter alpha = V / (2 f1 L), engine against the closed-form modal
    solution."""
    import numpy as np

    from .engine.api import RunSpec, TimeGrid, simulate_batch
    from .guideway import GirderPlant, current_pd_for
    from .guideway.study import moving_force_amplification
    from .plotting import plot_guideway_fryba

    g, u = base.girder, base.unit
    F = float(u.static_loads_N[0])
    f1, L = float(g.frequencies_Hz[0]), g.span_m
    alphas = np.array([0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5])
    speeds = alphas * 2 * f1 * L
    sep = u.positions_m[-1] - u.positions_m[0]
    T = L / speeds.min()
    forces = (F,) + (0.0,) * (u.n_points - 1)  # one force, on the rear point
    specs = [RunSpec(controller=current_pd_for(base), plant=GirderPlant(
        base, speed_m_s=float(v), start_m=sep, girder_alone_forces_N=forces))
        for v in speeds]
    res = simulate_batch(specs, TimeGrid(duration_s=round(T, 4), dt_s=1e-5,
                                         controller_rate_Hz=1e4))
    static = F * L ** 3 / (48 * g.bending_stiffness_Nm2)
    mid = np.sin(np.arange(1, g.n_modes + 1) * np.pi / 2)
    g0 = 2 * u.mechanics().n_dof
    daf = []
    for v, r in zip(speeds, res, strict=True):
        on = r.time <= L / v
        daf.append(float(np.max(r.states[on, g0:g0 + g.n_modes] @ mid) / static))
    # the closed form, densely, with the same modes
    a_line = np.linspace(0.02, 0.55, 107)
    line = [moving_force_amplification(g, F, a) for a in a_line]
    report["fryba"] = {"force_N": F, "alpha": alphas.tolist(), "speed_m_s": speeds.tolist(),
                       "daf_engine": daf,
                       "daf_closed_form": [moving_force_amplification(g, F, a)
                                           for a in alphas]}
    print("  Fryba (girder alone, a constant force crossing at alpha = V/(2 f1 L)): dynamic "
          "amplification " + ", ".join(f"{a:g}: {d:.4f}" for a, d in zip(alphas, daf,
                                                                         strict=True)))
    p = out / "fryba_daf.png"
    plot_guideway_fryba(alphas, daf, a_line, line, p)
    return [p]


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from .scenario import load_scenario, scenario_path, shipped_scenarios

    for name in shipped_scenarios():
        sc = load_scenario(name)
        print(f"{name:16s} {sc.title}\n{'':16s} {scenario_path(name)}")
    return 0


def _cmd_controllers(args: argparse.Namespace) -> int:
    from .controllers import controller_class, controller_names

    for name in controller_names():
        cls = controller_class(name)
        units = cls().parameter_units()
        params = ", ".join(f"{k}={v}" + (f" [{units[k]}]" if k in units else "")
                           for k, v in cls.params_spec.items()) or "-"
        print(f"{name:12s} {cls.description}\n{'':12s} parameters: {params}")
    print("\nunits are those of the default options; the paper's symbols (kp, c1, K2 ...) "
          "keep their names, and their units follow the options 'structure'/'units'")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .bench.config import SCHEDULING
    from .controllers import controller_names

    ctrl_help = (f"a registered controller ({', '.join(controller_names())}) or your own "
                 f"as package.module:Class")

    ap = argparse.ArgumentParser(
        prog="maglev",
        description="Model, simulate and compare levitation controllers for EMS maglev "
                    "vehicles under time delay and disturbances.")
    from . import __version__

    ap.add_argument("--version", action="version", version=f"maglev-control {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("simulate", help="simulate one closed-loop run; write CSV, PNG, JSON",
                       description="Simulate one closed-loop levitation run.")
    s.add_argument("--scenario", default=None,
                   help="a scenario TOML file or the name of a shipped one (maglev scenarios)")
    s.add_argument("--controller", default=None,
                   help=f"{ctrl_help} (default pd, or the scenario's)")
    s.add_argument("--param", action="append", type=_param, metavar="NAME=VALUE",
                   help="controller parameter, repeatable (e.g. kp_N_per_m=9e4)")
    s.add_argument("--target-gap", type=_gap, default=None, help="target gap (default 8.5mm)")
    s.add_argument("--start", default="skids", choices=["skids", "target", "paper-literal"],
                   help="initial gap: on the skids at 16 mm (default), at the target, or the "
                        "paper's literal 1.6 mm")
    s.add_argument("--initial-gap", type=_gap, default=None, help="explicit initial gap")
    s.add_argument("--delay", type=_delay_arg, default=0.0,
                   help="constant measurement delay with its unit, e.g. 1ms (default 0), or "
                        "'can' for the CAN-bus model")
    s.add_argument("--bus-load", type=float, default=None, help="with --delay can (default 0.6)")
    s.add_argument("--bitrate", default=None, help="with --delay can (default 500k)")
    s.add_argument("--priority", default=None, help="with --delay can: lowest (default) or "
                                                     "highest")
    s.add_argument("--sensor-period", type=_time, default=None,
                   help="with --delay can: gap-sensor frame period (default 1ms)")
    s.add_argument("--actuation-delay", type=_time, default=0.0, help="command delay")
    s.add_argument("--duration", type=_time, default=None,
                   help="simulated time (default 5 s, or the scenario's)")
    s.add_argument("--dt", type=_time, default=1e-5, help="RK4 step (default 10us)")
    s.add_argument("--format", choices=["csv", "parquet"], default="csv",
                   help="trajectory file: CSV (default) or Parquet (a tenth of the size; the "
                        "settings in its metadata; SimulationResult.from_parquet reads it)")
    s.add_argument("--rate", type=_freq, default=1e4, help="controller rate (default 10kHz)")
    s.add_argument("--plant-input", default="current", choices=["current", "current_lag",
                                                                 "voltage"])
    s.add_argument("--current-limit", type=float, default=30.0, help="A (default 30)")
    s.add_argument("--gap-noise", type=_gap, default=0.0, help="gap sensor noise std")
    s.add_argument("--velocity-noise", type=float, default=0.0, help="m/s std")
    s.add_argument("--current-noise", type=float, default=0.0, help="A std")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--record-every", type=int, default=1, help="record one tick in N")
    s.add_argument("--engine", default="auto", choices=["auto", "compiled", "python"])
    s.add_argument("--impl", dest="controller_impl", default="auto",
                   choices=["auto", "numba", "python", "c", "c-float32"],
                   help="(also --controller-impl) how the law runs: the engine's own (auto), "
                        "or the law exported to C (c, c-float32: compiled by the system "
                        "compiler, called from the plain-Python engine's loop)")
    s.add_argument("--out", default="out/simulate", help="output directory")
    s.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("plant", help="print the Table 1 magnet's derived quantities")
    p.add_argument("--gap", type=_gap, default=None, help="operating gap (default 8.5mm)")
    p.set_defaults(func=_cmd_plant)

    d = sub.add_parser("design", help="solve the ARC's delay-Riccati equation (Eq. 21)",
                       description="Solve Eq. 21 and print P, its eigenvalues, the residual, "
                                   "K1, K2, K3 and the closed-loop poles of the linear part.")
    d.add_argument("--units", default="mm", choices=["mm", "si"], help="gain units")
    d.add_argument("--k2", type=float, nargs=2, default=[35.4, 8.12], metavar=("KP", "KD"))
    d.add_argument("--a2", type=float, nargs=2, default=None, metavar=("A11", "A22"),
                   help="diagonal of A2 [1/s]")
    d.add_argument("--a2-seed", type=int, default=None,
                   help="draw the paper's random A2 from this seed")
    d.add_argument("--q", type=float, nargs=2, default=None, help="diagonal of Q (default I)")
    d.add_argument("--j", type=float, nargs=2, default=None, help="diagonal of J (default I)")
    d.add_argument("--baselines", action="store_true",
                   help="also print the PID interpretations' poles, SMC and LQR gains")
    d.add_argument("--out", default=None,
                   help="also write poles.png (the closed-loop poles; with --baselines the "
                        "PID interpretations' too) and design.json here")
    d.set_defaults(func=_cmd_design)

    b = sub.add_parser("canbus", help="simulate CAN traffic; delay statistics of the gap "
                                      "sensor frame against the analytic bound",
                       description="Discrete-event CAN bus with background load.")
    b.add_argument("--bitrate", default="500k", help="125k, 250k, 500k or 1M (default 500k)")
    b.add_argument("--load", type=float, default=0.6, help="target total bus load (0..1)")
    b.add_argument("--period", type=_time, default=1e-3, help="sensor frame period (1ms)")
    b.add_argument("--priority", default="lowest", help="lowest, highest or an identifier")
    b.add_argument("--duration", "--seconds", dest="seconds", type=_time, default=20.0,
                   help="simulated bus time (20 s); --seconds is the older spelling")
    b.add_argument("--buffer", default="overwrite", choices=["overwrite", "fifo"])
    b.add_argument("--command-frame", action="store_true", help="also send the command frame")
    b.add_argument("--ber", type=float, default=0.0, help="bit error rate")
    # a real bus's nodes run on their own clocks with release jitter, so the sensor
    # frame's phase against the background wanders: with neither the statistics depend
    # on the drawn phases (our choice of values, not the paper's; CanBusDelay's defaults)
    b.add_argument("--jitter", type=float, default=DEFAULT_JITTER_FRACTION,
                   help="background release jitter as a fraction of the period "
                        f"({DEFAULT_JITTER_FRACTION:g})")
    b.add_argument("--drift-ppm", type=float, default=DEFAULT_DRIFT_PPM,
                   help="background node clocks drawn within +-this drift [ppm] "
                        f"({DEFAULT_DRIFT_PPM:g})")
    b.add_argument("--traffic-seeds", type=int, default=5,
                   help="background draws to run, from --traffic-seed on; the statistics "
                        "are given per draw, pooled, and as the spread across draws (5)")
    b.add_argument("--hop-latency", type=_time, default=20e-6, help="software latency per hop")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--traffic-seed", type=int, default=0)
    b.add_argument("--out", default="out/canbus")
    b.set_defaults(func=_cmd_canbus)

    r = sub.add_parser("reproduce", help="reproduce the paper's simulation study (Table 2, "
                                         "Figures 4-9) and write the report",
                       description="Run PID, SMC, arc and arc-paper on Cases 1 and 2 and write "
                                   "figures, Table 2 side by side, sweeps and report.html.")
    r.add_argument("--out", default="out", help="output directory (default out)")
    r.add_argument("--quick", action="store_true", help="short runs (tests, a first look)")
    r.add_argument("--no-bench", action="store_true",
                   help="skip the real-time bench section (PID and ARC, 20 s each)")
    r.set_defaults(func=_cmd_reproduce)

    mg = sub.add_parser("margin", help="delay margin: exact linear margin, crossing frequency, "
                                       "rightmost roots, stability chart, nonlinear critical "
                                       "delay")
    mg.add_argument("--controller", default="arc", help=f"{ctrl_help} (default arc)")
    mg.add_argument("--param", action="append", type=_param, metavar="NAME=VALUE")
    mg.add_argument("--scenario", default=None, help="take the plant from a scenario")
    mg.add_argument("--rate", type=_freq, default=1e4, help="controller rate (10kHz)")
    mg.add_argument("--linear-only", action="store_true", help="skip the nonlinear bisection")
    mg.add_argument("--delay-location", default="measurement", choices=["measurement", "state"],
                    help="where the delay acts: the measurement/actuation path, or the "
                         "paper's A2 X(t - tau) term")
    mg.add_argument("--a2", type=float, nargs=2, default=None, metavar=("A11", "A22"),
                    help="diagonal of A2 for --delay-location state")
    mg.add_argument("--out", default="out/margin")
    mg.set_defaults(func=_cmd_margin)

    lp = sub.add_parser("loop", help="the linearised loop in the frequency domain with the "
                                     "exact delay: Bode, Nyquist, gain/phase/delay margins, Ms")
    lp.add_argument("--controller", default="arc", help=f"{ctrl_help} (default arc)")
    lp.add_argument("--param", action="append", type=_param, metavar="NAME=VALUE")
    lp.add_argument("--scenario", default=None, help="take the plant from a scenario")
    lp.add_argument("--rate", type=_freq, default=1e4, help="controller rate (10kHz)")
    lp.add_argument("--delay", type=_delay_list, default=(0.0,),
                    help="the loop's delay, or several: 0,1ms,2ms (default 0)")
    lp.add_argument("--pade", type=int, default=None,
                    help="also build the python-control loop with a Pade delay of this order")
    lp.add_argument("--sweep", default=None, metavar="FILE",
                    help="the margins of every run of a sweep file (its drawn controller, "
                         "mass and constant delay) instead of one loop")
    lp.add_argument("--runs", type=int, default=None,
                    help="with --sweep: the first N runs (default the file's)")
    lp.add_argument("--out", default="out/loop")
    lp.set_defaults(func=_cmd_loop)

    cm = sub.add_parser("compare", help="overlay saved runs (maglev simulate --out DIRs) and "
                                        "tabulate their step metrics")
    cm.add_argument("dirs", nargs="+", help="run directories (or trajectory files)")
    cm.add_argument("--about", choices=["target", "final"], default="target",
                    help="step metrics about the target (default) or the final value")
    cm.add_argument("--out", default="out/compare")
    cm.set_defaults(func=_cmd_compare)

    sw = sub.add_parser("sweep", help="Monte Carlo sweep from a TOML file; resumable store, "
                                      "local processes or a Dask cluster")
    sw.add_argument("file", help="sweep file (see maglev_control.sweep)")
    sw.add_argument("--out", default="out/sweep")
    sw.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    sw.add_argument("--executor", default="inprocess", choices=["inprocess", "processes",
                                                                 "dask"])
    sw.add_argument("--workers", type=int, default=2, help="local processes (--executor "
                                                           "processes)")
    sw.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://...)")
    sw.add_argument("--block-size", type=int, default=None,
                    help="runs per unit of work and store write (default: 128 per core)")
    sw.add_argument("--runs", type=int, default=None, help="override the file's run count")
    sw.set_defaults(func=_cmd_sweep)

    tn = sub.add_parser("tune", help="tune a controller to a specification (TOML) with "
                                     "CMA-ES; held-out check, delay margin, bench run")
    tn.add_argument("file", help="specification file (see maglev_control.tune)")
    tn.add_argument("--out", default="out/tune")
    tn.add_argument("--resume", action="store_true",
                    help="continue an interrupted tuning run from its store")
    tn.add_argument("--generations", type=int, default=None, help="override the file's")
    tn.add_argument("--population", type=int, default=None, help="override the file's")
    tn.add_argument("--draws", type=int, default=None, help="override the file's")
    tn.add_argument("--held-out", type=int, default=None,
                    help="override the file's held_out_runs (0: no held-out check)")
    tn.add_argument("--no-bench", action="store_true", help="skip the real-time bench run")
    tn.set_defaults(func=_cmd_tune)

    bn = sub.add_parser("bench", help="real-time test bench: controller and plant nodes over "
                                      "a CAN interface (python-can)",
                        description="Run a controller in real time against the plant emulator "
                                    "over python-can; record timing; replay offline.")
    bn.add_argument("--controller", default="pd", help=f"{ctrl_help} (default pd)")
    bn.add_argument("--param", action="append", type=_param, metavar="NAME=VALUE")
    bn.add_argument("--duration", type=_time, default=20.0,
                    help="wall-clock time of the real-time run (20 s); unlike simulate's "
                         "--duration, which is simulated time")
    bn.add_argument("--rate", type=_freq, default=1000.0, help="controller rate (1kHz)")
    bn.add_argument("--interface", default="virtual",
                    help="virtual (threads), udp_multicast (processes, loopback), or a "
                         "python-can hardware interface (socketcan, pcan, ...) with --channel")
    bn.add_argument("--channel", default=None, help="interface channel (hardware: e.g. can0)")
    bn.add_argument("--bitrate", default=500000, help="bit/s (hardware, emulated arbitration)")
    bn.add_argument("--port", type=int, default=None, help="udp_multicast port (default free)")
    bn.add_argument("--extra-delay", type=_time_range, default=(0.0, 0.0),
                    help="injected sensor-frame delay: 2ms, or a uniform range 1ms..3ms")
    bn.add_argument("--bus-load", type=float, default=0.0,
                    help="background CAN load 0..1: real frames + emulated arbitration delay")
    bn.add_argument("--no-background-frames", action="store_true",
                    help="with --bus-load: only the emulated arbitration delay")
    bn.add_argument("--mass-offset", type=float, default=0.0, help="plant mass offset [kg]")
    bn.add_argument("--gap-noise", type=_gap, default=0.0, help="gap sensor noise std")
    bn.add_argument("--watchdog", type=_time, default=0.05, help="command timeout (50ms)")
    bn.add_argument("--spin", type=_time, default=3e-4,
                    help="busy-wait before each tick (0.3ms; 0 sleeps: more jitter)")
    bn.add_argument("--scheduling", default="auto", choices=list(SCHEDULING),
                    help="node processes: SCHED_FIFO where allowed (auto, default), "
                         "required (realtime: root or CAP_SYS_NICE), or the normal scheduler")
    bn.add_argument("--seed", type=int, default=0)
    bn.add_argument("--impl", dest="controller_impl", default="numba",
                    choices=["numba", "c", "c-float32"],
                    help="(also --controller-impl) the controller node runs the compiled law "
                         "(numba) or the law exported to C (maglev export-c), float64 or "
                         "float32")
    bn.add_argument("--nodes", default="both", choices=["both", "controller", "plant"],
                    help="run both nodes (default), the controller alone against a plant "
                         "elsewhere on the interface (a rig), or the plant emulator alone "
                         "(a software rig for a controller elsewhere)")
    bn.add_argument("--quiet", action="store_true", help="no live status line")
    bn.add_argument("--no-replay", action="store_true", help="skip the offline replay")
    bn.add_argument("--out", default="out/bench")
    bn.add_argument("--assemble", metavar="DIR", default=None,
                    help="build the result of a run in DIR from its nodes' logs (DIR/raw), "
                         "e.g. after the supervisor was killed; runs nothing")
    bn.set_defaults(func=_cmd_bench)

    gw = sub.add_parser("guideway", help="two-point unit on a flexible girder: eigenvalues "
                        "rigid vs flexible, exact delay margins, stability map over k_I x f1")
    gw.add_argument("action", nargs="?", default="all",
                    choices=["all", "eig", "margin", "map", "run", "ride", "fryba", "scenario"])
    gw.add_argument("--scenario", default=None, metavar="FILE_OR_NAME",
                    help="scenario: a guideway scenario file or a shipped name "
                         "(li2015-two-point, li2015-ride, four-point-bogie)")
    gw.add_argument("--case", choices=list(GUIDEWAY_CASES), default="li2015-two-point",
                    help="vehicle and girder: li2015-two-point (V2, the published set), "
                         "seed-one-point (V1), four-point-bogie (V3; both demonstration "
                         "sets, not from the literature)")
    gw.add_argument("--law", choices=["current-pd", "current-observer"], default="current-pd",
                    help="run/ride: per-point law (current-pd: the magnet's velocity measured "
                         "exactly; current-observer: gap LPF and velocity observer on the "
                         "magnets' accelerometers)")
    gw.add_argument("--bus-load", dest="bus_load", type=float, default=0.0,
                    help="run/ride: one 500 kbit/s CAN bus at this load carrying every "
                         "point's sensor frame (0: none; replaces --delay)")
    gw.add_argument("--k-I", dest="k_I", type=_positive_float, nargs="+", default=[65.0, 80.0],
                    metavar="V_PER_A", help="current-loop gains for the eigenvalues "
                    "(default 65 80)")
    gw.add_argument("--margin-k-I", dest="margin_k_I", type=_positive_float, nargs="+",
                    default=[70.0, 80.0, 100.0, 120.0], metavar="V_PER_A",
                    help="gains for the delay-margin table (default 70 80 100 120)")
    gw.add_argument("--f1", type=_freq, default=None, metavar="HZ",
                    help="girder first frequency (EI adjusted; default the published 5.589)")
    gw.add_argument("--modes", type=int, default=2, help="girder modes kept (default 2)")
    gw.add_argument("--velocity", choices=["magnet", "gap"], default="magnet",
                    help="the rate k_d multiplies: the magnet's absolute velocity (default, "
                    "Li et al. 2015) or the gap rate")
    gw.add_argument("--duration", type=_time, default=10.0,
                    help="run: simulated time (10 s)")
    gw.add_argument("--delay", type=_time, default=0.0,
                    help="run: measurement delay of both points (0)")
    gw.add_argument("--push", type=_gap, default=1e-5,
                    help="run: initial displacement of the rear magnet (10um)")
    gw.add_argument("--rate", type=_freq, default=1e4, help="run: controller rate (10kHz)")
    gw.add_argument("--speed", type=_positive_float, default=100.0, metavar="M_PER_S",
                    help="ride: speed (100 m/s)")
    gw.add_argument("--spans", type=int, default=3, help="ride: spans crossed (3)")
    gw.add_argument("--level", choices=["low", "high"], default="low",
                    help="ride: German spectrum class (low interference)")
    gw.add_argument("--scale", type=_positive_float, default=1.0,
                    help="ride: profile amplitude scale (1)")
    gw.add_argument("--seed", type=int, default=0, help="ride: profile seed (0)")
    gw.add_argument("--ride-k-I", dest="ride_k_I", type=_positive_float, default=100.0,
                    metavar="V_PER_A", help="ride: current-loop gain (100 V/A)")
    gw.add_argument("--out", default="out/guideway", help="output folder")
    gw.set_defaults(func=_cmd_guideway)

    sc = sub.add_parser("scenarios", help="list the shipped scenarios")
    sc.set_defaults(func=_cmd_scenarios)

    c = sub.add_parser("controllers", help="list the registered controllers")
    c.set_defaults(func=_cmd_controllers)

    ex = sub.add_parser("export-c", help="export a controller's compiled law as C99 "
                                         "(<name>.h, <name>.c), checked with the C compiler",
                        description="Translate the controller's compiled law to C99: a "
                                    "parameter struct filled with the designed values, an "
                                    "explicit state, <name>_init and <name>_step. Verify it "
                                    "in closed loop with 'maglev simulate --controller-impl "
                                    "c' or 'maglev bench --controller-impl c'.")
    ex.add_argument("--controller", default=None,
                    help=f"{ctrl_help} (default: the scenario's, else pd)")
    ex.add_argument("--param", action="append", type=_param, metavar="NAME=VALUE")
    ex.add_argument("--scenario", default=None,
                    help="design for this scenario's plant and controller rate (a file or a "
                         "shipped name)")
    ex.add_argument("--rate", type=_freq, default=None,
                    help="controller rate (default: the scenario's, else 10kHz)")
    ex.add_argument("--float", dest="float_type", default="float64",
                    choices=["float64", "float32"], help="arithmetic of the C (float64)")
    ex.add_argument("--name", default=None, help="C prefix (default: the controller's name)")
    ex.add_argument("--out", required=True, help="output directory")
    ex.set_defaults(func=_cmd_export_c)
    return ap


#: the commands that run the compiled engine (a cold kernel cache is announced)
_COMPILES = frozenset({"simulate", "reproduce", "margin", "sweep", "tune", "bench"})


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``maglev`` console script."""
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    # --controller-impl is spelled out here, not declared to argparse: declared, it would
    # make every abbreviation of --controller (--contr, --control) ambiguous
    argv = [("--impl" + a[len("--controller-impl"):]) if a == "--controller-impl"
            or a.startswith("--controller-impl=") else a for a in argv]
    for flag, value in zip(argv, argv[1:], strict=False):
        # argparse reads "--delay -1ms" as two options and says only "expected one argument"
        if flag.startswith("--") and "=" not in flag and re.match(r"-\.?\d", value) and \
                not re.fullmatch(r"-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", value):
            ap.error(f"{flag} {value}: a value that starts with '-' must be written "
                     f"{flag}={value}")
    args = ap.parse_args(argv)
    if args.command == "sweep" and args.executor == "processes" and args.workers < 1:
        ap.error("--workers must be >= 1")
    if not getattr(args, "func", None):
        ap.print_help()
        return 2
    created = None
    try:
        if getattr(args, "out", None) is not None and args.command not in _READS_OUT:
            created = _check_out(args.out)
        if args.command in _COMPILES and not getattr(args, "linear_only", False) \
                and getattr(args, "engine", "compiled") != "python":
            from .engine import _cache

            if _cache.is_cold():  # else the first progress line would seem to hang
                print(f"maglev {args.command}: compiling the simulation kernels (the first "
                      f"run of this version takes a few minutes, once; they are cached)",
                      file=sys.stderr)
        return int(args.func(args) or 0)
    except (MaglevError, ValueError, ImportError) as exc:
        _drop_if_empty(created)
        print(f"maglev {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.command in ("sweep", "tune"):
            print(f"maglev {args.command}: interrupted; what finished is stored in "
                  f"{args.out}/ — run the same command with --resume to continue",
                  file=sys.stderr)
        else:
            print(f"maglev {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file the command writes: one line, not a traceback
        _drop_if_empty(created)
        where = f": {exc.filename}" if exc.filename else ""
        print(f"maglev {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2


#: commands whose --out names something to read (nothing to prepare)
_READS_OUT: set[str] = set()


def _drop_if_empty(created: Path | None) -> None:
    """Remove the output directory this command created if the failed command left
    nothing in it (an error leaves no trace behind)."""
    if created is not None:
        try:
            created.rmdir()  # only an empty directory goes
        except OSError:
            pass


def _check_out(out: str) -> Path | None:
    """Refuse an output directory the command could not write, before any work: an
    existing file, a path through a file, a directory without write permission; create
    it otherwise (so a failure cannot leave half the outputs behind). Returns the
    directory when this call created it."""
    from .errors import ConfigurationError

    p = Path(out)
    if p.exists() and not p.is_dir():
        raise ConfigurationError(f"--out {out}: a file of that name exists; give a directory")
    anc = p
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigurationError(f"--out {out}: {anc} is a file, not a directory")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigurationError(f"--out {out}: {anc} is not writable by this user")
    existed = p.exists()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigurationError(f"--out {out}: cannot create it ({exc.strerror or exc})") \
            from None
    return None if existed else p


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
