"""The communication link between the stations: delay, jitter and loss, deterministic for a seed.

Pure (no clock, no I/O; standard library only, so that the namespace emulator of
tests/tools/netns.py can run it in a bare process). One `LinkModel` per direction; each packet
handed to it gets `transit()`: its one-way delay [s], or None when it is lost.

Delay: constant `delay_ms` plus jitter drawn uniformly in [-jitter_ms, +jitter_ms] (netem's
`delay D J` without a distribution table), so the delay has mean D and variance J^2 / 3, and never
goes below D - J >= 0. Each packet draws its own delay, so when 2 J exceeds the send period the
packets arrive out of order (as through netem's time-sorted queue); the receivers' sequence
filters (common.linkfilter) drop the older ones that arrive after a newer one.

Loss: with `burst_len` = 0, each packet is lost independently with probability `loss` (mean run of
consecutive losses 1 / (1 - loss)). With `burst_len` = L >= 1, the two-state Gilbert-Elliott
model in its simple form (netem's `loss gemodel p r`: nothing lost in the good state, everything
in the bad one): good -> bad with probability p, bad -> good with r = 1 / L, so losses come in
bursts of mean length L and the stationary loss rate is p / (p + r) = `loss`, i.e.
p = loss r / (1 - loss).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass


@dataclass(frozen=True)
class LinkParams:
    """One direction's figures (config keys link.delay_ms, link.jitter_ms, link.loss,
    link.burst_len)."""

    delay_ms: float = 0.0  # one-way constant delay [ms]
    jitter_ms: float = 0.0  # half-width of the uniform jitter [ms], <= delay_ms
    loss: float = 0.0  # stationary loss probability in [0, 1)
    burst_len: float = 0.0  # mean burst length [packets]; 0: independent loss

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delay_ms) and 0.0 <= self.jitter_ms <= self.delay_ms):
            raise ValueError(
                f"need 0 <= jitter_ms <= delay_ms, got delay_ms {self.delay_ms:g}, "
                f"jitter_ms {self.jitter_ms:g}"
            )
        if not 0.0 <= self.loss < 1.0:
            raise ValueError(f"link.loss must be in [0, 1), got {self.loss:g}")
        if self.burst_len != 0.0 and not self.burst_len >= 1.0:
            raise ValueError(
                f"link.burst_len must be 0 (independent) or >= 1, got {self.burst_len:g}"
            )
        if self.bursty and self.p_good_bad > 1.0:
            raise ValueError(
                f"loss {self.loss:g} with bursts of {self.burst_len:g} needs a good->bad "
                f"probability {self.p_good_bad:.3g} > 1; use burst_len >= "
                f"{self.loss / (1.0 - self.loss):.3g}"
            )

    @property
    def bursty(self) -> bool:
        return self.burst_len > 0.0 and self.loss > 0.0

    @property
    def p_bad_good(self) -> float:
        """r: the probability of leaving the bad (losing) state at a packet."""
        return 1.0 / self.burst_len if self.bursty else 1.0 - self.loss

    @property
    def p_good_bad(self) -> float:
        """p: the probability of entering the bad state, from loss = p / (p + r)."""
        r = self.p_bad_good
        return self.loss * r / (1.0 - self.loss) if self.loss > 0.0 else 0.0

    @property
    def impaired(self) -> bool:
        """True when any packet can be lost or delayed by a random amount."""
        return self.jitter_ms > 0.0 or self.loss > 0.0

    def netem_args(self) -> list[str]:
        """The same figures for `tc qdisc ... netem` (delay D J, loss X% or loss gemodel p% r%)."""
        a = ["delay", f"{self.delay_ms:g}ms"]
        if self.jitter_ms > 0:
            a.append(f"{self.jitter_ms:g}ms")
        if self.bursty:
            a += [
                "loss",
                "gemodel",
                f"{100 * self.p_good_bad:.6g}%",
                f"{100 * self.p_bad_good:.6g}%",
            ]
        elif self.loss > 0:
            a += ["loss", f"{100 * self.loss:g}%"]
        return a


class LinkModel:
    """One direction of the link: `transit()` per packet -> its delay [s] or None (lost).

    The generator is seeded with `seed` (any int or str; a str seeds Python's Mersenne Twister
    through SHA-512, so it is the same in every process), so a run is reproducible.
    """

    __slots__ = ("params", "_rng", "_bad", "_lo", "_span", "_p", "_r")

    def __init__(self, params: LinkParams, seed: int | str = 0) -> None:
        self.params = params
        self._rng = random.Random(seed)
        self._bad = False
        self._lo = (params.delay_ms - params.jitter_ms) * 1e-3
        self._span = 2.0 * params.jitter_ms * 1e-3
        self._p, self._r = params.p_good_bad, params.p_bad_good

    def lost(self) -> bool:
        """Advance the loss process by one packet: True if this packet is lost."""
        if self._p <= 0.0:
            return False
        u = self._rng.random()
        if self._bad:
            self._bad = u >= self._r
        else:
            self._bad = u < self._p
        return self._bad

    def delay_s(self) -> float:
        """The one-way delay of a packet that gets through [s]."""
        if self._span <= 0.0:
            return self._lo
        return self._lo + self._span * self._rng.random()

    def transit(self) -> float | None:
        """One packet: its delay [s], or None when the loss process drops it."""
        return None if self.lost() else self.delay_s()


def pair(params: LinkParams, seed: int) -> tuple[LinkModel, LinkModel]:
    """Console -> slave and slave -> console models of one link, on separate random streams."""
    return LinkModel(params, f"{seed}:console->slave"), LinkModel(params, f"{seed}:slave->console")
