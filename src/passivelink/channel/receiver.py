"""Receiver side of a channel: keep the newest packet, estimate the delay rate.

A receiver accepts a packet only if its sequence number is newer than the newest accepted one
(reordered, duplicated and replayed packets are dropped) and holds its payload until a newer one
arrives. The same functions serve the simulated channel and the live UDP nodes.

The delay rate Tdot that the power observers need (eq 27-28) is estimated from packet timestamps
alone (no clock synchronisation: only differences of one clock enter). Three estimators, chosen by
`gains.tdot_estimator` (docs/paper.md, "The delay rate"):

- "delay-derivative" (default): T_k = recv_k - send_k is the delay of the newest accepted packet
  (held between packets); y is its low-pass, backward Euler with time constant tau, updated every
  control period at local time t_n; Tdot_n = (y_n - y_{n-1}) / (t_n - t_{n-1}). The Tdot samples
  telescope: their time integral is y_end - y_start, so for a stationary delay the mean rate is
  zero up to (y_end - y_start)/duration (unbiased); a clock offset shifts every T_k alike and
  cancels.
- "rate-filter": the project's first estimator, one update per accepted packet of
  raw = 1 - d(send)/d(recv) with weight d(recv)/(tau + d(recv)), then held. Biased under random
  delay (the weight is not proportional to d(recv), and late packets -- raw > 0 -- come after long
  gaps): kept to reproduce earlier results.
- "zero": Tdot = 0 (the constant-delay observers).
Each is bounded to [-bound, bound].
"""

from ..blocks.device import saturate
from ..core.jit import jitable
from ..core.layout import (
    RX_DELAY, RX_DELAY_LP, RX_N_ACCEPTED, RX_RECV_T, RX_SEND_T, RX_SEQ, RX_TDOT, RX_TICK_T,
)

# gains.tdot_estimator -> the code in the run's parameters (core/layout P_TDOT_MODE)
TDOT_ESTIMATORS = {"delay-derivative": 0.0, "rate-filter": 1.0, "zero": 2.0}
TDOT_DELAY_DERIVATIVE = TDOT_ESTIMATORS["delay-derivative"]
TDOT_RATE_FILTER = TDOT_ESTIMATORS["rate-filter"]


@jitable
def delay_rate_update(tdot, send_prev, recv_prev, send_t, recv_t, tau, bound):
    """The "rate-filter" estimator's update at an accepted packet (see the module docstring).

    Over two accepted packets, T = recv - send gives Tdot = 1 - d(send)/d(recv); the raw value is
    low-passed with weight d(recv)/(tau + d(recv)) and bounded to [-bound, bound].
    """
    d_recv = recv_t - recv_prev
    if d_recv <= 0.0:
        return tdot
    raw = 1.0 - (send_t - send_prev) / d_recv
    w = d_recv / (tau + d_recv)
    return saturate(tdot + w * (raw - tdot), bound)


@jitable
def accept(rx, seq, send_t, recv_t, tau, bound, mode):
    """Offer a packet to receiver state `rx`. Returns True if it is newer and was accepted."""
    if seq <= rx[RX_SEQ]:
        return False
    if rx[RX_N_ACCEPTED] > 0.0:
        if mode == TDOT_RATE_FILTER:
            rx[RX_TDOT] = delay_rate_update(rx[RX_TDOT], rx[RX_SEND_T], rx[RX_RECV_T], send_t, recv_t, tau, bound)
    else:
        # the first packet starts the low-pass at its delay: no start-up transient
        rx[RX_DELAY_LP] = recv_t - send_t
        rx[RX_TICK_T] = recv_t
    rx[RX_SEQ] = seq
    rx[RX_SEND_T] = send_t
    rx[RX_RECV_T] = recv_t
    rx[RX_DELAY] = recv_t - send_t
    rx[RX_N_ACCEPTED] += 1.0
    return True


@jitable
def delay_derivative(delay, y, tick_t, tdot, t, tau, bound):
    """The "delay-derivative" update at local time t [s]: advance the low-pass y of the newest
    packet's delay to t (backward Euler, y += h/(tau + h) (T - y), h = t - t_prev) and return
    (y, t, Tdot = (y - y_prev)/h bounded). Scalars only: called out of line it costs no array
    arguments (see delay_rate)."""
    h = t - tick_t
    if h <= 0.0:
        return y, tick_t, tdot
    inv_h = 1.0 / h  # computed beside the low-pass, not after it (blocks/observers.py, "Divisions")
    y1 = y + h / (tau + h) * (delay - y)
    return y1, t, saturate((y1 - y) * inv_h, bound)


@jitable
def delay_rate(rx, t, tau, bound, mode):
    """The delay-rate estimate at local time t [s], once per control period after delivery:
    "delay-derivative" updates it (delay_derivative), "rate-filter" returns what `accept` left,
    "zero" returns 0."""
    if mode == TDOT_DELAY_DERIVATIVE and rx[RX_N_ACCEPTED] > 0.0:
        rx[RX_DELAY_LP], rx[RX_TICK_T], rx[RX_TDOT] = delay_derivative(
            rx[RX_DELAY], rx[RX_DELAY_LP], rx[RX_TICK_T], rx[RX_TDOT], t, tau, bound)
    return rx[RX_TDOT]
