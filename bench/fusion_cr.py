"""Does the CR mean anything? Simulated vessel with ground truth, degraded scenario (multipath
near land, an outage, a position jump, a compass disturbance), through the fusion engine.

Prints Spearman's rho between CR and the true position error of the fused estimate at each CR
message, and the ROC AUC of (100 - CR) for detecting "true error > 2x nominal GPS error", against
a naive baseline: confidence from the covariance trace alone (-sigma(P_pos)). Beside them, two
reference scores: a perfect yes/no detector of those samples, and an oracle that knows every part
of the fused error but the simulated receiver's wandering bias (read from the simulator): it
ranks by |fused error - bias|. Neither is a bound a CR cannot pass: the first is binary, and the
bias's wander over minutes, unlike its level, shows in the fixes' Doppler track (the offset rule,
docs/fusion.md), which the second ignores. With --state-bound K, a third: a score that knows the
degradation state exactly (where, when and how much multipath, the outage, the jump) but no noise
of this run: the mean true error at each stamp over K runs of other seeds (the same path and
schedule; the simulated vessel steers by its true state). Per run, the mean CR of the healthy
update samples: what the CR costs where nothing is wrong.
Goal (issue 4): rho <= -0.6 and AUC >= 0.85.

    python bench/fusion_cr.py [--duration 600] [--seed 0 [1 2 ...]] [--set fusion_setting=value ...]
        [--sensor sim_setting=value ...] [--scenario scenarios/degraded_default.toml] [--spans]
        [--state-bound K]
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu, spearmanr

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from schemas.registry import CR, GPS, TRUTH  # noqa: E402
from services.fusion import confidence  # noqa: E402
from services.fusion.engine import FusionEngine  # noqa: E402
from services.fusion.settings import FusionSettings  # noqa: E402
from services.sensors.settings import SensorsSettings  # noqa: E402
from services.sensors.sim.engine import Simulation  # noqa: E402
from services.sensors.sim.offline import run_sim  # noqa: E402
from usv import chart as chart_mod  # noqa: E402
from usv import settings as settings_mod  # noqa: E402

# First seed of --state-bound's runs: far from the seeds a benchmark reports
STATE_SEED0 = 1000

# Waypoints (grid cells of the default chart): along the breakwater, through its gap, past the
# island — within the scenario's 60 m multipath range of land for much of the run.
PATH_XY = [(80, 90), (160, 138), (230, 136), (230, 200), (198, 246), (200, 300)]


def roc_auc(positive: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` for ``positive``: the Mann-Whitney U statistic over
    n_pos * n_neg (ties count one half)."""
    pos, neg = score[positive], score[~positive]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    return float(mannwhitneyu(pos, neg).statistic) / (len(pos) * len(neg))


def collect(scenario: str, seed: int, duration: float, fs: FusionSettings,
            sensors: SensorsSettings) -> dict:
    """Run the simulated vessel through the engine; per CR message: stamp, CR, mode, true error of
    the fused estimate, sigma(P_pos); plus the raw fixes' true errors and the nominal GPS error."""
    ss = dataclasses.replace(sensors, scenario=scenario, seed=seed)
    ch = chart_mod.load(ss.chart)
    path = [ch.geo.cell_to_en(x + 0.5, y + 0.5) for x, y in PATH_XY]
    eng = FusionEngine(fs, ch.geo)
    sim = Simulation(ss, ch)
    truth_t: list[int] = []
    truth_en: list[tuple[float, float]] = []
    samples = []  # (stamp, cr, mode, fused e, n, sigma(P_pos), receiver bias e, n)
    fixes: list[tuple[int, float, float]] = []  # raw GPS fixes, east/north
    for topic, msg in run_sim(sim, duration, path_en=path):
        if topic is TRUTH:
            truth_t.append(msg["stamp_ns"])
            truth_en.append((msg["east_m"], msg["north_m"]))
            continue
        if topic is GPS:
            fixes.append((msg["stamp_ns"], *ch.geo.latlon_to_en(msg["lat_deg"], msg["lon_deg"])))
        for out_topic, out in eng.handle(topic, msg):
            if out_topic is CR:
                x = eng.kf.x[:, 0]
                b = sim.gps.bias  # the simulated receiver's own bias at its latest fix
                samples.append((out["stamp_ns"], out["cr_pct"], out["mode"], float(x[0]),
                                float(x[1]), confidence.sigma(eng.kf.P[:2, :2]), float(b[0]),
                                float(b[1])))

    def truth_at(t: int) -> tuple[float, float]:
        i = min(max(bisect.bisect_left(truth_t, t), 1), len(truth_t) - 1)
        t0, t1 = truth_t[i - 1], truth_t[i]
        w = 0.0 if t1 == t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        (e0, n0), (e1, n1) = truth_en[i - 1], truth_en[i]
        return e0 + w * (e1 - e0), n0 + w * (n1 - n0)

    err = [math.hypot(e - truth_at(t)[0], n - truth_at(t)[1]) for t, _, _, e, n, *_ in samples]
    # the fused error less the receiver's bias (which the filter passes nearly whole: τ 120 s):
    # every part of the error but the one no single fix observes
    unbiased = [math.hypot(e - truth_at(t)[0] - be, n - truth_at(t)[1] - bn)
                for t, _, _, e, n, _, be, bn in samples]
    raw = [math.hypot(e - truth_at(t)[0], n - truth_at(t)[1]) for t, e, n in fixes]
    return {"t": np.array([s[0] for s in samples]) * 1e-9, "cr": np.array([s[1] for s in samples]),
            "mode": np.array([s[2] for s in samples]), "err": np.array(err),
            "sigma": np.array([s[5] for s in samples]), "raw": np.array(raw),
            "unbiased": np.array(unbiased), "good_floor": fs.cr_good_min_pct,
            # nominal GPS error: horizontal RMS of a healthy fix, sqrt(2) x the per-axis 1-sigma
            "nominal": math.sqrt(2.0) * math.hypot(ss.gps_noise_m, ss.gps_bias_m)}


def report(d: dict, verbose: bool = True) -> tuple[float, ...]:
    """Print the run's numbers; returns (rho, AUC, naive rho, naive AUC, the perfect detector's
    rho, the all-but-bias oracle's rho, the state-known score's rho: NaN without d["expected"],
    the rho of the CR tied in the good band, the mean CR of the healthy update samples)."""
    err_a, cr_a, naive_a, modes = d["err"], d["cr"], -d["sigma"], d["mode"]
    raw, nominal = d["raw"], d["nominal"]
    fused_upd = err_a[modes == "update"]
    bad = err_a > 2.0 * nominal
    rho = spearmanr(cr_a, err_a).statistic
    rho_n = spearmanr(naive_a, err_a).statistic
    auc, auc_n = roc_auc(bad, -cr_a), roc_auc(bad, -naive_a)
    # what rho a perfect yes/no detector of the positives would reach: within the healthy
    # majority a consistency measure cannot rank (the innovation is independent of the error)
    rho_o = spearmanr(-bad.astype(float), err_a).statistic
    # ...and a score that knows every part of the fused error exactly but the receiver's bias:
    # E|b + m| given m, b ~ N(0, bias² I), rises with |m|, so -|m| ranks as it does
    score_u = -d["unbiased"]
    rho_u = spearmanr(score_u, err_a).statistic
    expected = d.get("expected")
    rho_s = math.nan if expected is None else spearmanr(-expected, err_a).statistic
    # how much the CR's jitter within the good band costs: its values at or above the band's
    # floor (Table III's min(re_g)) all tied, as a CR that read 100 for every good fix would be
    tied = np.minimum(cr_a, d["good_floor"])
    rho_t = spearmanr(tied, err_a).statistic
    # what the CR costs where nothing is wrong: its mean over the healthy update samples
    ok = ~bad & (modes == "update")
    cr_ok = float(cr_a[ok].mean()) if ok.any() else math.nan
    out = (rho, auc, rho_n, auc_n, rho_o, rho_u, rho_s, rho_t, cr_ok)
    if not verbose:
        return out
    print(f"filter sanity: raw fix error RMS / median {math.sqrt(float(np.mean(raw ** 2))):.2f}"
          f" / {np.median(raw):.2f} m over {len(raw)} fixes; fused error at the "
          f"{len(fused_upd)} fused fixes {math.sqrt(float(np.mean(fused_upd ** 2))):.2f} / "
          f"{np.median(fused_upd):.2f} m")
    by_mode = ", ".join(f"{m} {int((modes == m).sum())}" for m in sorted(set(modes)))
    print(f"CR messages: {len(cr_a)} ({by_mode}); fused true error RMS "
          f"{math.sqrt(float(np.mean(err_a ** 2))):.2f} m, median {np.median(err_a):.2f} m, "
          f"max {err_a.max():.2f} m; "
          f"threshold 2 x {nominal:.2f} m: {int(bad.sum())} positives")
    print(f"{'':24}{'Spearman rho':>14}{'ROC AUC':>10}")
    print(f"{'CR (usv/nav/cr)':24}{rho:>14.3f}{auc:>10.3f}")
    print(f"{'naive: -sigma(P_pos)':24}{rho_n:>14.3f}{auc_n:>10.3f}")
    for m in sorted(set(modes)):
        sel = modes == m
        print(f"  {m:9} n {int(sel.sum()):4}  mean CR {cr_a[sel].mean():6.1f}  mean error "
              f"{err_a[sel].mean():6.2f} m  error > threshold {int(bad[sel].sum()):4}  of which "
              f"CR >= 80: {int((bad & sel & (cr_a >= 80)).sum())}")
    print(f"{'bound: perfect detector':24}{rho_o:>14.3f}{1.0:>10.3f}  (binary: 1 if positive)")
    print(f"{'bound: all but bias':24}{rho_u:>14.3f}{roc_auc(bad, -score_u):>10.3f}  "
          "(-|fused error - receiver bias|: an oracle)")
    if expected is not None:
        print(f"{'bound: state known':24}{rho_s:>14.3f}{roc_auc(bad, expected):>10.3f}  "
              "(-mean error at the stamp over other seeds' runs)")
    # ...and the CR among the healthy update samples (true error below the threshold), which
    # that argument says it cannot rank
    rho_h = spearmanr(cr_a[ok], err_a[ok]).statistic
    print(f"{'healthy updates only':24}{rho_h:>14.3f}{'':>10}  (n {int(ok.sum())}: CR vs error "
          f"where error <= threshold; their mean CR {cr_ok:.1f} %)")
    print(f"{'CR tied in the good band':24}{rho_t:>14.3f}"
          f"{roc_auc(bad, -tied):>10.3f}  (every CR >= {d['good_floor']:g} % counted as one)")
    # where rho is decided: the CR's own values dealt out again in the error's order within one
    # class (the other's left as they are)
    for name, cls in (("healthy", ~bad), ("degraded", bad)):
        c, idx = cr_a.copy(), np.flatnonzero(cls)
        c[idx[np.argsort(err_a[idx], kind="stable")]] = np.sort(cr_a[idx])[::-1]
        print(f"{'if ranked right: ' + name:24}{spearmanr(c, err_a).statistic:>14.3f}{'':>10}"
              f"  (the CRs of its {name} samples, every mode, put in their error's order)")
    print(f"goal rho <= -0.6: {'met' if rho <= -0.6 else 'NOT met'}; AUC >= 0.85: "
          f"{'met' if auc >= 0.85 else 'NOT met'}; vs naive: rho {rho / rho_n:.2f}x, "
          f"AUC {auc / auc_n:.2f}x")
    return out


def spans(t: np.ndarray, mask: np.ndarray, gap_s: float = 3.0) -> list[tuple[float, float, int]]:
    """(first, last stamp, count) of each run of ``mask`` samples less than ``gap_s`` apart."""
    out: list[tuple[float, float, int]] = []
    for ti in t[mask]:
        if out and ti - out[-1][1] < gap_s:
            out[-1] = (out[-1][0], ti, out[-1][2] + 1)
        else:
            out.append((ti, ti, 1))
    return out


def print_spans(d: dict) -> None:
    """Where the CR is wrong: bad samples at CR >= 50 (misses) and healthy ones below 50 (false
    alarms), as spans of sim time."""
    bad = d["err"] > 2.0 * d["nominal"]
    for name, of, mask in (("misses (error > threshold, CR >= 50)", bad, d["cr"] >= 50),
                           ("false alarms (error <= threshold, CR < 50)", ~bad, d["cr"] < 50)):
        runs = spans(d["t"], of & mask)
        text = " ".join(f"{a:.0f}-{b:.0f} s ({n})" for a, b, n in runs) or "none"
        print(f"  {name}: {int((of & mask).sum())} of {int(of.sum())}: {text}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=600.0, help="sim seconds")
    p.add_argument("--seed", type=int, nargs="+", default=[0],
                   help="one or more seeds; with several, a summary table follows")
    p.add_argument("--scenario", default="scenarios/degraded_default.toml")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a fusion setting, e.g. cr_k=1.5")
    p.add_argument("--sensor", action="append", default=[], metavar="NAME=VALUE",
                   help="a simulated sensor setting, e.g. gps_speed_noise_mps=0.3")
    p.add_argument("--spans", action="store_true",
                   help="also print where the CR misses and where it raises false alarms")
    p.add_argument("--state-bound", type=int, default=0, metavar="K",
                   help="also the bound of a score knowing the degradation state: the mean error "
                        f"over K runs of seeds {STATE_SEED0}, {STATE_SEED0 + 1}, ...")
    a = p.parse_args(argv)
    try:
        if bad := [kv for kv in a.set + a.sensor if "=" not in kv]:
            raise ValueError(f"{', '.join(bad)}: NAME=VALUE expected")
        sensor = dict(kv.split("=", 1) for kv in a.sensor)
        if own := sorted({"seed", "scenario"} & set(sensor)):
            raise ValueError(f"--sensor {', '.join(own)}: use --{own[0]}")
        fs = settings_mod.load(FusionSettings, "fusion", env={},
                               flags=dict(kv.split("=", 1) for kv in a.set))
        ss = settings_mod.load(SensorsSettings, "sensors", env={}, flags=sensor)
    except ValueError as exc:  # an unknown name or a bad value: as argparse would say it
        p.error(str(exc))
    rows = []
    print(f"CR settings: cr_profile {fs.cr_profile}, cr_k {fs.cr_k:.3f}, cr_reset_hold_s "
          f"{fs.cr_reset_hold_s}, cr_window_s {fs.cr_window_s}, outage_k {fs.outage_k:.3f}")
    others = [collect(a.scenario, STATE_SEED0 + j, a.duration, fs, ss)
              for j in range(a.state_bound)]
    for seed in a.seed:
        print(f"--- {a.scenario}, seed {seed}")
        d = collect(a.scenario, seed, a.duration, fs, ss)
        if others:  # every run has its own CR stamps (rejections, outages): interpolated
            d["expected"] = np.mean([np.interp(d["t"], o["t"], o["err"]) for o in others], axis=0)
        rows.append((seed, *report(d)))
        if a.spans:
            print_spans(d)
    if len(rows) > 1:
        print(f"summary {a.scenario} {' '.join(a.set + a.sensor)}")
        print(f"{'seed':>6}{'CR rho':>9}{'CR AUC':>9}{'naive rho':>11}{'naive AUC':>11}"
              f"{'rho bounds: yes/no':>20}{'all but bias':>14}{'state known':>13}"
              f"{'CR tied':>9}{'healthy CR':>12}")
        for seed, rho, auc, rho_n, auc_n, rho_o, rho_u, rho_s, rho_t, cr_ok in rows:
            print(f"{seed:>6}{rho:>9.3f}{auc:>9.3f}{rho_n:>11.3f}{auc_n:>11.3f}{rho_o:>20.3f}"
                  f"{rho_u:>14.3f}{rho_s:>13.3f}{rho_t:>9.3f}{cr_ok:>12.1f}")
        m = np.array([r[1:] for r in rows]).mean(axis=0)
        print(f"{'mean':>6}{m[0]:>9.3f}{m[1]:>9.3f}{m[2]:>11.3f}{m[3]:>11.3f}{m[4]:>20.3f}"
              f"{m[5]:>14.3f}{m[6]:>13.3f}{m[7]:>9.3f}{m[8]:>12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
