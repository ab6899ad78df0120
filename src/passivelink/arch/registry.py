"""Named architectures (controllers) and what each one is."""

from __future__ import annotations

from dataclasses import dataclass

from . import layout as L


@dataclass(frozen=True)
class Architecture:
    name: str
    code: int
    transmits: str
    summary: str
    paper: str


ARCHITECTURES = {
    a.name: a
    for a in (
        Architecture("direct", L.ARCH_DIRECT, "x_m, v_m / f_s",
                     "Slave PD on the delayed master position/velocity, force reflected; no passivity measure.",
                     "baseline"),
        Architecture("wave", L.ARCH_WAVE, "wave variables u, w",
                     "Niemeyer-Slotine wave variables with impedance b; slave PD on the integrated wave velocity.",
                     "eq 5, 9"),
        Architecture("tdpa", L.ARCH_TDPA, "v_m, E_in / f_s, E_in",
                     "Energy-based two-port TDPA: POs at both ports, impedance PC at the master, admittance PC at the slave; velocity sent, so position drifts.",
                     "sec. II-A, [11]-[14]"),
        Architecture("r-passivity", L.ARCH_RPASS, "r_m / f_s",
                     "r = v + lambda x sent (eq 21), slave r-controller (eq 25); no PO/PC (observers logged only).",
                     "eq 21-25"),
        Architecture("power-pc", L.ARCH_POWERPC, "r_m / f_s",
                     "Power observers (eq 26-28), slave admittance PC on r (eq 31-32), impedance PC on the felt force: the benchmark of Fig. 5.",
                     "eq 26-28, 31-32, Fig. 5"),
        Architecture("proposed", L.ARCH_PROPOSED, "r_m / f_s",
                     "Slave PC (eq 31-32) plus adaptive master damping B_act (eq 29-30, sign corrected, bounded).",
                     "eq 26-32, Fig. 6, 8, 9"),
    )
}


class UnknownController(ValueError):
    pass


def get_architecture(name: str) -> Architecture:
    try:
        return ARCHITECTURES[name]
    except KeyError:
        allowed = ", ".join(ARCHITECTURES)
        raise UnknownController(f"controller {name!r} is unknown; allowed: {allowed}") from None
