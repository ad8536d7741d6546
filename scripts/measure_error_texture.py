"""What the texture of the report's error figures (5.10, 5.13) is made of, measured with
realistic and with ideal sensing.

Runs cases 3 and 4 (12 s, as the report does) once with the realistic sensor chain and once
with ideal sensing and prints, per run, what
:func:`telehaptic_mj.outputs.report.error_texture` measures: how often theta_ref changes
and by how much (the master's encoder counts), the RMS of e above 20 Hz, and the sawtooth
teeth of e3 per second. Usage: python scripts/measure_error_texture.py (about a minute).
"""

from __future__ import annotations

import dataclasses

from telehaptic_mj.control.sensing import Sensing
from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import case_config, curve_pair
from telehaptic_mj.outputs.report import TEXTURE_SPLIT_HZ, error_texture


def main() -> None:
    curves = curve_pair()
    print(f"{'run':22s} {'theta_ref moves':>15s} {'median move [mrad]':>20s} "
          f"{'RMS e > ' + format(TEXTURE_SPLIT_HZ, 'g') + ' Hz [mrad]':>24s} {'e3 teeth/s':>10s}")
    for key in ("3", "4"):
        for profile in ("realistic", "ideal"):
            cfg = dataclasses.replace(case_config(key, curves, duration=12.0),
                                      sensing=Sensing(profile=profile))
            x = error_texture(simulate(cfg))
            mrad = " ".join(f"{1e3 * v:6.3f}" for v in x.ref_jump)
            high = " ".join(f"{1e3 * v:6.4f}" for v in x.high_rms)
            print(f"case {key}, {profile:13s} {100 * x.ref_change_fraction:13.0f} % {mrad:>20s} "
                  f"{high:>24s} {x.teeth_per_s:10.1f}", flush=True)


if __name__ == "__main__":
    main()
