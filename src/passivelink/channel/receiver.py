"""Receiver side of a channel: keep the newest packet, estimate the delay rate.

A receiver accepts a packet only if its sequence number is newer than the newest accepted one
(reordered, duplicated and replayed packets are dropped) and holds its payload until a newer one
arrives. The same function serves the simulated channel and the live UDP nodes.
"""

from ..core.jit import jitable
from ..core.layout import RX_N_ACCEPTED, RX_RECV_T, RX_SEND_T, RX_SEQ, RX_TDOT


@jitable
def delay_rate_update(tdot, send_prev, recv_prev, send_t, recv_t, tau, bound):
    """Online estimate of dT/dt from packet timestamps (no clock synchronisation).

    Over two accepted packets, T = recv - send gives Tdot = 1 - d(send)/d(recv); only differences
    of one clock each appear, so offsets between the two machines' clocks cancel. The raw value
    is wild under random delay (every held sample has Tdot = 1, every fresh one a large negative
    jump), so it is low-passed with time constant tau [s] (weight d(recv)/(tau + d(recv))) and
    bounded to [-bound, bound].
    """
    d_recv = recv_t - recv_prev
    if d_recv <= 0.0:
        return tdot
    raw = 1.0 - (send_t - send_prev) / d_recv
    w = d_recv / (tau + d_recv)
    tdot = tdot + w * (raw - tdot)
    if tdot > bound:
        tdot = bound
    elif tdot < -bound:
        tdot = -bound
    return tdot


@jitable
def accept(rx, seq, send_t, recv_t, tau, bound):
    """Offer a packet to receiver state `rx`. Returns True if it is newer and was accepted."""
    if seq <= rx[RX_SEQ]:
        return False
    if rx[RX_N_ACCEPTED] > 0.0:
        rx[RX_TDOT] = delay_rate_update(rx[RX_TDOT], rx[RX_SEND_T], rx[RX_RECV_T], send_t, recv_t, tau, bound)
    rx[RX_SEQ] = seq
    rx[RX_SEND_T] = send_t
    rx[RX_RECV_T] = recv_t
    rx[RX_N_ACCEPTED] += 1.0
    return True
