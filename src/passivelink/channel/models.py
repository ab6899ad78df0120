"""Channel models: the delay and the fate of every packet, one direction at a time.

Packets are sent once per control period; packet k leaves at t_k = k dt. A model gives each packet a
delay [s] or NaN (lost). Sampling is vectorised numpy, seeded per direction, so the same scenario
yields the same packets in the reference engine, the batch engine and the live proxy.
"""

from __future__ import annotations

import csv
import stat
from pathlib import Path

import numpy as np

from ..scenario import config as cfg


class ChannelInputError(ValueError):
    """A channel input (e.g. a delay trace file) cannot be used; the message names it."""


RANDOM_DELAYS = (cfg.UniformDelay, cfg.NormalDelay, cfg.ExponentialDelay)  # models that use the generator


def sample_delays(delay: cfg.Delay, rng: np.random.Generator, send_times_s: np.ndarray) -> np.ndarray:
    """Delay [s] of each packet sent at `send_times_s` (no loss applied)."""
    n = send_times_s.shape[0]
    if isinstance(delay, cfg.ConstantDelay):
        return np.full(n, delay.value_s)
    if isinstance(delay, cfg.SinusoidalDelay):
        return delay.mean_s + delay.amplitude_s * np.sin(2 * np.pi * delay.frequency_hz * send_times_s)
    if isinstance(delay, cfg.UniformDelay):
        return rng.uniform(delay.low_s, delay.high_s, n)
    if isinstance(delay, cfg.NormalDelay):
        return _truncated_normal(rng, delay.mean_s, delay.std_s, delay.low_s, delay.high_s, n)
    if isinstance(delay, cfg.ExponentialDelay):
        # Inverse CDF of the exponential truncated to [0, max - shift].
        span = delay.max_s - delay.shift_s
        u = rng.random(n) * (1.0 - np.exp(-span / delay.scale_s))
        return delay.shift_s - delay.scale_s * np.log1p(-u)
    if isinstance(delay, cfg.TraceDelay):
        return _trace_delays(delay.path, send_times_s)
    raise TypeError(f"unknown delay model {delay!r}")


def _truncated_normal(rng, mean, std, low, high, n):
    if std == 0.0:
        return np.full(n, min(max(mean, low), high))
    out = rng.normal(mean, std, n)
    bad = (out < low) | (out > high)
    for _ in range(200):  # rejection; each round keeps the accepted samples
        if not bad.any():
            break
        out[bad] = rng.normal(mean, std, int(bad.sum()))
        bad = (out < low) | (out > high)
    return np.clip(out, low, high)


MAX_CSV_BYTES = 1 << 30  # 1 GiB of text: ~50 M rows, more than any run's packets


def read_csv_columns(path: Path, what: str, required: tuple[str, ...], optional: tuple[str, ...] = ()
                     ) -> dict[str, np.ndarray]:
    """Numeric columns of a CSV file with a header row (UTF-8); `what` names the input in errors.

    Every way a file can be unusable is one ChannelInputError line: unreadable, too big, binary or
    not UTF-8, no such column, a short row, a non-numeric or non-finite value (NaN, inf).
    """
    where = f"{what} {str(path)!r}"
    try:
        st = Path(path).stat()
        if not stat.S_ISREG(st.st_mode):  # a folder, /dev/zero, a FIFO: nothing to read, or no end to it
            raise ChannelInputError(f"{where}: not a regular file")
        if st.st_size > MAX_CSV_BYTES:
            raise ChannelInputError(f"{where}: larger than {MAX_CSV_BYTES >> 30} GiB")
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            rows = list(reader)
    except ChannelInputError:
        raise
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise ChannelInputError(f"{where}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    except UnicodeDecodeError:
        raise ChannelInputError(f"{where}: not UTF-8 text (a CSV file with a header row is expected)") from None
    except csv.Error as exc:  # NUL bytes, unterminated quotes
        raise ChannelInputError(f"{where}: not a CSV file ({exc})") from None
    need = " and ".join(repr(c) for c in required) + (f" (and optionally {', '.join(map(repr, optional))})"
                                                   if optional else "")
    if any(c not in header for c in required) or not rows:
        raise ChannelInputError(f"{where}: needs a header with column{'s' if len(required) > 1 else ''} {need} "
                                f"and at least one row")
    out = {}
    for c in required + tuple(c for c in optional if c in header):
        i = header.index(c)
        try:
            col = np.array([float(r[i]) for r in rows if r], dtype=np.float64)
        except IndexError:
            raise ChannelInputError(f"{where}: a row has fewer fields than the header") from None
        except ValueError:
            raise ChannelInputError(f"{where}: non-numeric value in column {c!r}") from None
        if not np.all(np.isfinite(col)):
            raise ChannelInputError(f"{where}: column {c!r} has a non-finite value (NaN or inf)")
        out[c] = col
    return out


def read_delay_trace(path: Path) -> tuple[np.ndarray | None, np.ndarray]:
    """Read a delay trace CSV: column `delay_s` and optional `t`. Raises ChannelInputError."""
    cols = read_csv_columns(path, "channel delay trace", ("delay_s",), ("t",))
    d, t = cols["delay_s"], cols.get("t")
    if np.any(d < 0):
        raise ChannelInputError(f"channel delay trace {str(path)!r}: delay_s must be finite and >= 0")
    if t is not None and np.any(np.diff(t) <= 0):
        raise ChannelInputError(f"channel delay trace {str(path)!r}: column t must increase")
    return t, d


def _trace_delays(path, send_times_s):
    t, d = read_delay_trace(path)
    if t is None:
        return np.resize(d, send_times_s.shape[0])  # one delay per packet, cycled
    return np.interp(send_times_s, t, d)


def sample_losses(loss: cfg.Loss, rng: np.random.Generator, n: int) -> np.ndarray:
    """Boolean mask of lost packets."""
    if isinstance(loss, cfg.NoLoss):
        return np.zeros(n, dtype=bool)
    if isinstance(loss, cfg.BernoulliLoss):
        return rng.random(n) < loss.probability
    if isinstance(loss, cfg.GilbertElliottLoss):
        bad = gilbert_elliott_states(rng, n, loss.p_good_to_bad, loss.p_bad_to_good)
        p = np.where(bad, loss.loss_bad, loss.loss_good)
        return rng.random(n) < p
    raise TypeError(f"unknown loss model {loss!r}")


def gilbert_elliott_states(rng, n, p_gb, p_bg):
    """Markov chain good(False)/bad(True) for n packets, starting good.

    Sojourn times of a two-state chain are geometric, so the chain is built from alternating
    geometric run lengths (good, bad, good, ...) instead of a per-packet loop. The run lengths are
    drawn in vectorised blocks with one `rng.geometric` call each, which draws them in the same
    order from the same stream as one call per run: the generator's state is kept before a block
    and, when the block holds more runs than the n packets need, restored and exactly the needed
    runs drawn again, so the draws that follow (the losses) see the stream where a run-by-run
    loop would have left it (gilbert_elliott_states_loop, the definition; tested equal).
    """
    if p_gb <= 0.0:
        return np.zeros(n, dtype=bool)
    if p_bg <= 0.0:  # the first bad state lasts for ever
        states = np.zeros(n, dtype=bool)
        states[min(int(rng.geometric(p_gb)), n):] = True
        return states
    lengths = []
    total = 0
    drawn = 0  # runs drawn so far: run k is good for even k, bad for odd k
    mean_pair = 1.0 / p_gb + 1.0 / p_bg
    while total < n:
        block = int(min(n - total + 1, 1.25 * 2.0 * (n - total) / mean_pair + 16))
        p = np.where((drawn + np.arange(block)) % 2 == 0, p_gb, p_bg)
        state = rng.bit_generator.state
        runs = np.minimum(rng.geometric(p), n)  # a run longer than n is cut (as min(run, n - total))
        reach = total + np.cumsum(runs)
        need = int(np.searchsorted(reach, n)) + 1  # runs of this block up to the one reaching n
        if need < block:  # this block drew more than the chain needs: draw exactly those again
            rng.bit_generator.state = state
            runs = np.minimum(rng.geometric(p[:need]), n)
        else:
            need = block
        lengths.append(runs)
        total = int(total + runs.sum())
        drawn += need
    lengths = np.concatenate(lengths)
    lengths[-1] -= total - n  # the last run is cut at n
    kinds = np.arange(lengths.shape[0]) % 2 == 1
    return np.repeat(kinds, lengths)


def gilbert_elliott_states_loop(rng, n, p_gb, p_bg):
    """The chain of gilbert_elliott_states drawn one run at a time (the definition, for the tests)."""
    if p_gb <= 0.0:
        return np.zeros(n, dtype=bool)
    bad = False
    lengths, kinds = [], []
    total = 0
    while total < n:
        p_leave = p_bg if bad else p_gb
        run = n if p_leave <= 0.0 else int(rng.geometric(p_leave))
        run = min(run, n - total)
        lengths.append(run)
        kinds.append(bad)
        total += run
        bad = not bad
    return np.repeat(np.array(kinds, dtype=bool), lengths)[:n]


STREAMS = {"forward": 1, "backward": 2}  # RNG stream of each direction


def send_times(n: int, dt: float, chunk: int = 0) -> np.ndarray:
    """Send instants [s] of packets chunk*n .. (chunk+1)*n - 1 (packet k leaves at k dt)."""
    return (chunk * n + np.arange(n)) * dt


def link_delays(link: cfg.Link, seed: int, stream: int, n: int, dt: float, chunk: int = 0) -> np.ndarray:
    """Per-packet delay [s] of one direction, NaN where the packet is lost.

    chunk 0 is packets 0..n-1 of a run (what the simulator uses). A run that goes on longer (the
    live proxy) takes chunk c = packets c*n .. (c+1)*n - 1 from independent streams
    [seed, stream, 0|1, c] with the same models (a Gilbert-Elliott chain restarts in the good state).
    """
    key = [seed, stream]
    rng_delay = np.random.default_rng(key + [0] + ([chunk] if chunk else []))
    rng_loss = np.random.default_rng(key + [1] + ([chunk] if chunk else []))
    d = sample_delays(link.delay, rng_delay, send_times(n, dt, chunk))
    lost = sample_losses(link.loss, rng_loss, n)
    d = d.astype(np.float64, copy=True)
    d[lost] = np.nan
    return d


def direction_delays(sc: cfg.Scenario, direction: str, seed: int, n: int) -> np.ndarray:
    """Per-packet delays [s] of one direction of scenario `sc` run with `seed` (NaN = lost).

    A packet delayed beyond channel.max_delay_s is dropped by the channel, so it is recorded as
    lost. The one place that turns a link model into a run's packets (prepare, batch, sweeps).
    """
    link = getattr(sc.channel, direction)
    try:
        d = link_delays(link, seed, STREAMS[direction], n, sc.simulation.dt_s)
    except ChannelInputError as exc:
        raise ChannelInputError(f"channel.{direction}.delay.path: {exc}") from None
    d[d > sc.channel.max_delay_s] = np.nan
    return d


def fixed_direction_delays(sc: cfg.Scenario, direction: str, n: int) -> np.ndarray:
    """Per-packet delays [s] of a direction whose delay model does not depend on the seed
    (constant, sinusoidal, trace), before loss, with the max_delay_s cut: direction_delays
    without the loss. The batch engine draws a run's losses on top (channel/batch.py)."""
    delay = getattr(sc.channel, direction).delay
    if isinstance(delay, RANDOM_DELAYS):
        raise TypeError(f"channel.{direction}.delay: {type(delay).__name__} depends on the seed")
    try:
        d = sample_delays(delay, None, send_times(n, sc.simulation.dt_s)).astype(np.float64, copy=True)
    except ChannelInputError as exc:
        raise ChannelInputError(f"channel.{direction}.delay.path: {exc}") from None
    d[d > sc.channel.max_delay_s] = np.nan
    return d
