"""Transfer methods compared on the switching bound (doc/switching.md): every
ordered pair of the four laws, switched every ``--every`` samples from k = 1 to 400 of the
paper's scenario (6 s, seed 0), worst ratio per method and, for the method that runs, per pair.

    .venv/bin/python bench/bench_switching.py [--every 5] [--methods observer_blend history …]
                                              [--radius 0.8] [--blend 60]
"""

import argparse
import dataclasses
import time
import warnings

import common  # noqa: F401
from rgpc_ros.core.switching import HistorySeeding, LawSwitcher, ObserverBlend

warnings.filterwarnings('ignore')


class OperatingPoint(HistorySeeding):
    """The new law seeded at the operating point (last u and y_m repeated)."""

    def take_over(self, ctl, old, new, k, past):
        u_old, ym_old, sig = past
        rt = self.laws[new].runtime()
        h = rt.history_needed
        rt.seed([u_old[k - 1]] * h, [ym_old[k - 1]] * h, sig.w_lead(rt.lead)[max(0, k - h):k])
        return rt


class Blend(OperatingPoint):
    """The new law from the operating point, the old one continued and blended out."""

    def __init__(self, laws, blend):
        super().__init__(laws)
        self.blend = blend

    def take_over(self, ctl, old, new, k, past):
        u_old, ym_old, sig = past
        rt = super().take_over(ctl, old, new, k, past)
        old_rt = self.laws[old].runtime()
        old_rt.seed(u_old[:k], ym_old[:k], sig.w_lead(old_rt.lead)[:k])
        sw = LawSwitcher({old: old_rt, new: rt}, old, blend=self.blend, radius=0.0)
        sw.switch(new)
        return sw


def methods(laws, blend, radius):
    """The transfer methods compared, by name ('observer_blend' is what runs)."""
    return {'observer_blend': ObserverBlend(blend, radius),
            'observer': ObserverBlend(0, radius),
            'history': HistorySeeding(laws), 'operating_point': OperatingPoint(laws),
            'blend': Blend(laws, blend)}


def main():
    from rgpc_ros.core.config import load_yaml, validate
    from rgpc_ros.core.design import design_all, scenario_from
    from rgpc_ros.core.switching import (BLEND_SAMPLES, OBSERVER_RADIUS, run_alone,
                                         simulate_switches, switch_ratios)
    from rgpc_ros.paths import config_path
    ap = argparse.ArgumentParser()
    ap.add_argument('--every', type=int, default=5)
    ap.add_argument('--methods', nargs='*', default=list(methods({}, 0, 0)))
    ap.add_argument('--radius', type=float, default=OBSERVER_RADIUS)
    ap.add_argument('--blend', type=int, default=BLEND_SAMPLES)
    a = ap.parse_args()
    p = validate(load_yaml(config_path('paper.yaml')))
    d = design_all(p)
    sc = dataclasses.replace(scenario_from(p), duration=6.0)
    n, window = sc.n_samples(d.te), 200
    ks = list(range(1, n - window, a.every))
    alone = run_alone(d.laws, d.plant, d.te, sc, n)
    print(f'{len(ks)} switch instants x 12 ordered pairs; ratios: output ≤ 2, Δu at the '
          f'switch ≤ 1, Δu over {BLEND_SAMPLES} samples (vs the unswitched runs)')
    compared = methods(d.laws, a.blend, a.radius)
    for method in a.methods:
        t0 = time.perf_counter()
        worst = {}
        for old in d.laws:
            runs = simulate_switches(d.laws, d.plant, d.te, sc, old, ks, window, n=n,
                                     method=compared[method])
            for (new, k), run in runs.items():
                r = switch_ratios(run, alone, old, new, k, window, transfer=BLEND_SAMPLES)
                w = worst.setdefault((old, new), dict.fromkeys(r, 0.0))
                for key, v in r.items():
                    w[key] = max(w[key], float(v))
        top = {key: max(w[key] for w in worst.values()) for key in ('output', 'du_switch',
                                                                     'du_transfer')}
        print(f'{method:>16}: output {top["output"]:9.3f}   Δu switch {top["du_switch"]:9.3f}'
              f'   Δu transfer {top["du_transfer"]:7.3f}   ({time.perf_counter() - t0:.0f} s)')
        if method == 'observer_blend':
            for (old, new), w in worst.items():
                print(f'    {old:>20} → {new:<20} output {w["output"]:.3f}  Δu switch '
                      f'{w["du_switch"]:.3f}  Δu transfer {w["du_transfer"]:.3f}')


if __name__ == '__main__':
    main()
