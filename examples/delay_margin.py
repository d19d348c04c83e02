"""Read a delay margin: exact (quasi-polynomial), from the Bode diagram, and in python-control.

    python examples/delay_margin.py [OUT]

For PD and ARC on the linearised magnet: the exact delay margin (no Padé), the same
margin read off the open loop L(jw) with the exact delay (phase margin / crossover),
the gain-factor interval and Ms, and python-control's margins of a Padé model.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from maglev_control import get_controller
from maglev_control.analysis import delay_margin, loop_margins, loop_model, open_loop, to_control
from maglev_control.analysis.frequency import frequency_grid
from maglev_control.plotting import plot_bode


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    curves, margins = {}, {}
    for name in ("pd", "arc"):
        ctrl = get_controller(name)
        loop = loop_model(ctrl)
        exact = delay_margin(loop)
        m = loop_margins(loop, delay_s=1e-3)
        print(f"{name}: exact delay margin {exact.tau_s * 1e3:.3f} ms at "
              f"{exact.frequency_Hz:.2f} Hz; with 1 ms in the loop: phase margin "
              f"{m.phase_margin_deg:.1f} deg, {m.delay_margin_s * 1e3:.3f} ms more delay "
              f"allowed, gain factors ({m.gain_margin_low:.3g}, {m.gain_margin_high:.3g}), "
              f"Ms {m.ms:.2f}")
        try:
            import control as ct

            cl = to_control(ctrl, delay_s=1e-3, pade_order=6)
            _, pm, _, _, wgc, _ = ct.stability_margins(cl.loop)
            print(f"   python-control, Pade order 6: phase margin {pm:.4f} deg at "
                  f"{wgc / (2 * math.pi):.3f} Hz")
        except ImportError:
            print("   (python-control not installed: pip install control)")
        w = frequency_grid(loop)
        curves[name] = (w, open_loop(loop, w, 1e-3))
        margins[name] = m
    plot_bode(curves, out / "bode_pd_arc.png", title="open loops with a 1 ms delay (exact)",
              margins=margins)
    print(f"wrote {out / 'bode_pd_arc.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples"))
