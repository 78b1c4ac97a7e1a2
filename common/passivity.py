"""Time-domain passivity of the delayed link (TDPA): a passivity observer and controller per port.

The link between the stations is a two-port (Ryu-Hannaford; Artigas et al. 2006, "TDPN"): at
the master port the channel applies the reflected force to the master and takes its velocity; at
the slave port it commands a velocity and meets the force the slave applies to the tissue.
Variables are taken in the master's frame, so that the layer sees the delay only (the scalings
k_p, k_f are the design's static power gain, which the paper's impedances account for):

    master port:  effort F_m = -k_f f_env,d (force on the master)   flow v_m       (Eq. 9's input)
    slave port:   effort F_s =  k_f f_env   (force on the tissue)   flow v_m,d    (Eq. 8's target)

P = F . v is the power *out* of the channel at a port. Each port keeps the energy that entered
the channel there, E_in = dt sum max(-P, 0), and what left it, E_out = dt sum max(P', 0) (P': the
power after the controller). E_in travels to the other side in the samples; the observer

    W(n) = E_in,peer(n - D) - E_out(n)                       (energy the channel may still give)

must stay >= 0 for the channel to be passive whatever the delay D (the peer's E_in as last
received: a lost or late sample only makes it smaller, which is safe). A port may also *keep*
energy that enters at its own port instead of sending it: it is then credited to its own
observer, W = E_in,peer(n - D) + E_kept - E_out, and never reported to the peer, so each joule
that entered is spent at most once and the two-port stays passive (the sum of the two outputs is
at most the sum of the two inputs). When this tick's output
P dt would make W negative, the controller lowers the output power to P' = W(n-1) / dt:

    impedance type (master, modifies the force):   F' = F - alpha v,   alpha = (P - P') / |v|^2
    admittance type (slave, modifies the velocity): v' = v - beta F,   beta  = (P - P') / |F|^2

so that W >= 0 after the controller acts, and |F' - F| <= |F| (resp. |v' - v| <= |v|). The
slave's velocity change moves its target away from the master's position (position drift);
`drift_flow` adds back -delta / tau_drift to the velocity before the controller, so the drift
is returned only with energy the observer has (Artigas et al. 2010; Coelho et al. 2019). The
drift always points out of the tissue: pressing in, the slave meets the force of D later than
the master paid for at D earlier, which with the tissue's stiffness is the larger one, and
retreating the same mismatch puts the surplus into the slave's *own* port (sent to the master,
which rarely needs it). So while the drift is above `DRIFT_KEEP_M` the slave keeps the energy
entering at its port (`keep=True`) and spends it on the correction (energy recycling; a
passivity-preserving drift compensation that spends only energy the channel took in).

Pure: floats in, floats out; the state is returned, never kept.
"""

from __future__ import annotations

from typing import NamedTuple

from common import ordered

TAU_DRIFT_S = 0.05  # [s] time constant of the drift compensation (docs/delay.md: 0.2 s left more)
DRIFT_KEEP_M = 1e-5  # [m] (master frame) above this drift the slave keeps its port's input energy


MODES = ("none", "tdpa")  # teleop.passivity


def enabled(mode: str) -> bool:
    """True for "tdpa", False for "none"; ValueError naming the accepted modes otherwise."""
    if mode not in MODES:
        raise ValueError(f"passivity must be one of {', '.join(MODES)}, got {mode!r}")
    return mode == "tdpa"


class PortState(NamedTuple):
    """Energies of one port [J, in the master's frame]."""

    e_in: float = 0.0  # energy into the channel at this port (sent to the peer)
    e_out: float = 0.0  # energy out of the channel at this port, after the controller
    e_peer: float = 0.0  # the peer port's e_in, the latest received
    e_diss: float = 0.0  # energy the controller dissipated here
    e_kept: float = 0.0  # energy that entered at this port and was kept here (never sent)

    @property
    def observed(self) -> float:
        """W: the passivity observer, e_peer + e_kept - e_out [J]."""
        return self.e_peer + self.e_kept - self.e_out


class PortOutput(NamedTuple):
    effort: list[float]  # (k,) after the controller
    flow: list[float]  # (k,)
    gain: float  # alpha [N s/m] or beta [m/(N s)] applied this tick (0: none)


def port_step(
    state: PortState,
    effort: list[float],
    flow: list[float],
    e_peer: float | None,
    dt: float,
    modify: str,
    keep: bool = False,
) -> tuple[PortState, PortOutput]:
    """One tick of one port's observer and controller.

    effort, flow: this tick's force [N] and velocity [m/s] (k,), P = effort . flow out of the
      channel; e_peer: the peer's E_in just received (None: nothing new); modify: "effort"
      (impedance type, the master's) or "flow" (admittance type, the slave's); keep: energy that
      enters at this port this tick goes to e_kept (this port's own budget) instead of e_in.
    """
    e_in, e_out, e_pr, e_diss, e_kept = state
    if e_peer is not None and e_peer > e_pr:
        e_pr = e_peer
    p = 0.0  # ordered.total of the products, written out (a generator costs a call per item)
    for e, f in zip(effort, flow, strict=True):
        p += e * f
    # (each new state is built whole: NamedTuple._replace costs about 1 µs of keyword handling)
    if p <= 0.0:
        if keep:
            e_kept = e_kept - p * dt
        else:
            e_in = e_in - p * dt
        out = PortState(e_in, e_out, e_pr, e_diss, e_kept)
        return out, PortOutput(list(effort), list(flow), 0.0)
    avail = max(0.0, e_pr + e_kept - e_out)  # the observer W (PortState.observed)
    if p * dt <= avail:
        out = PortState(e_in, e_out + p * dt, e_pr, e_diss, e_kept)
        return out, PortOutput(list(effort), list(flow), 0.0)
    p_new = avail / dt
    if modify == "effort":
        effort, gain = _lower(effort, flow, p - p_new)
    elif modify == "flow":
        flow, gain = _lower(flow, effort, p - p_new)
    else:
        raise ValueError(f"modify must be 'effort' or 'flow', got {modify!r}")
    out = PortState(e_in, e_out + avail, e_pr, e_diss + (p - p_new) * dt, e_kept)
    return out, PortOutput(effort, flow, gain)


def _lower(x: list[float], y: list[float], dp: float) -> tuple[list[float], float]:
    """x' = x - g y with g = dp / |y|^2, so that x' . y = x . y - dp (x . y > 0, so y != 0; a
    |y|^2 that underflows gives x' = 0, whose power 0 is within any budget)."""
    n2 = ordered.total(v * v for v in y)
    if n2 < _TINY:
        return [0.0] * len(x), 0.0
    g = dp / n2
    return [a - g * b for a, b in zip(x, y, strict=True)], g


_TINY = 1e-200


def drift_flow(flow: list[float], delta: list[float], tau_s: float = TAU_DRIFT_S) -> list[float]:
    """The slave port's velocity with the drift compensation -delta / tau added (before the
    controller, which passes it only as far as the observer's energy allows)."""
    return [v - d / tau_s for v, d in zip(flow, delta, strict=True)]


def keeps(delta: list[float], threshold_m: float = DRIFT_KEEP_M) -> bool:
    """Whether the slave port keeps its input energy: while the drift |delta| exceeds threshold."""
    return ordered.total(d * d for d in delta) > threshold_m * threshold_m


def drift_step(delta: list[float], flow_sent: list[float], flow_out: list[float], dt: float):
    """The drift delta [m] (target minus the master's position, master frame) after a tick whose
    master velocity was flow_sent and whose commanded velocity was flow_out."""
    return [d + (o - s) * dt for d, o, s in zip(delta, flow_out, flow_sent, strict=True)]
