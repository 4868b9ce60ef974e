"""A serial line's timing: how long bytes take on a UART, and how a host waits for the reply it expects.

Shared by the rig's own protocol (:mod:`hardware.protocol`, which re-exports these), its emulator, and the
servo buses (:mod:`hardware.bus`).
"""
from __future__ import annotations


def wire_seconds(nbytes: int, baud: int, bits_per_byte: int = 10) -> float:
    """Seconds ``nbytes`` take to cross a UART at ``baud`` (8N1: 10 bits per byte, start and stop bit included)."""
    return nbytes * bits_per_byte / baud


def poll_wait(now: float, due: float, before: float, after: float, longest: float) -> float:
    """How long (s) a host waiting for a reply expected at ``due`` (time.monotonic) sleeps in select from
    ``now``: until ``before`` ahead of ``due`` (at most ``longest``), 0 (a poll) from then until ``after`` past
    it, and ``longest`` again once it is that late (a lost reply does not keep a core busy). A process woken
    from select runs its first tens of microseconds slow on a shared machine; polling where the reply is
    due takes that off the round trip."""
    until = due - before
    if now < until:
        return min(longest, until - now)
    return 0.0 if now < due + after else longest


def rtt_mean(mean: float, sample: float) -> float:
    """The running mean of a link's round trips (s) after one more ``sample``: a quarter of the way towards it,
    one slow round trip counting at most 4x the mean (a stall does not keep the host polling late for long)."""
    return mean + 0.25 * (min(sample, 4.0 * mean) - mean)


def wire_rate(frame_bytes: int, baud: int, bits_per_byte: int = 10) -> float:
    """Frames per second one way at ``baud`` (8N1: 10 bits per byte)."""
    return baud / bits_per_byte / frame_bytes
