"""Time-domain passivity of one channel port: the observer and the controller (TDPA).

Ryu, Kwon and Hannaford, IEEE T-RA 20(2), 2004, and, with the energy sent
through the channel, Ryu, Artigas and Preusche, Mechatronics 20(7), 2010.
Each port of the channel counts the energy that entered the channel through
it (E_in) and that left through it (E_out), from the power p [W] flowing into
the channel at that port, and sends E_in to the other side. A port may put out
no more than the other port has put in, as received: the observer is
W = E_in,remote - E_out, and when this tick's output would make it negative,
the controller dissipates the excess with a variable damper, exactly that
much and no more. Energies are float64 state entries of the side (``E_IN``,
``E_OUT`` from an offset ``i``).
"""

from __future__ import annotations

import numpy as np

from common.jit import kernel
from common.layout import Layout

PORT = Layout(("e_in", 1), ("e_out", 1))  # a port's energies [J], from the offset ``i`` its caller gives
E_IN, E_OUT = PORT.at("e_in", "e_out")


@kernel
def excess(s: np.ndarray, i: int, p: float, dt: float, e_in_remote: float) -> float:
    """The part [J] of this tick's output energy (power ``p`` [W] into the channel, negative
    when the port outputs, over ``dt`` [s]) that the observer forbids; 0 when passive."""
    out = -p * dt if p < 0.0 else 0.0
    allowed = e_in_remote - s[i + E_OUT]
    if allowed < 0.0:
        allowed = 0.0
    return out - allowed if out > allowed else 0.0


@kernel
def account(s: np.ndarray, i: int, p: float, dt: float) -> None:
    """Add this tick's energy through the port, after any correction, to E_in or E_out."""
    if p > 0.0:
        s[i + E_IN] += p * dt
    else:
        s[i + E_OUT] -= p * dt


@kernel
def damping_gain(e: float, v2: float, dt: float) -> float:
    """The damper that dissipates ``e`` [J] in ``dt`` [s] against a flow of squared size
    ``v2``: e / (v2 dt), or 0 when there is nothing to dissipate or no flow to act on."""
    if e <= 0.0 or v2 <= 1e-18:
        return 0.0
    return e / (v2 * dt)
