"""Real-time set-up of the process: SCHED_FIFO, CPU affinity, locked memory,
and the systemd notification protocol (READY, WATCHDOG, STOPPING)."""
from __future__ import annotations

import ctypes
import os
import socket

MCL_CURRENT, MCL_FUTURE = 1, 2


def apply(priority: int, cpu: int, lock_memory: bool) -> list[str]:
    """Ask for what the configuration wants; returns one message per refusal."""
    problems = []
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as exc:
            problems.append(f"CPU affinity {cpu} refused: {exc.strerror}")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except PermissionError:
            problems.append(f"SCHED_FIFO priority {priority} refused: needs CAP_SYS_NICE or "
                            "LimitRTPRIO (the systemd unit grants it); running without")
        except OSError as exc:
            problems.append(f"SCHED_FIFO priority {priority} refused: {exc.strerror}")
    if lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            problems.append(f"mlockall refused: {os.strerror(err)} (needs CAP_IPC_LOCK or "
                            "LimitMEMLOCK=infinity)")
    return problems


class SystemdNotifier:
    """sd_notify without libsystemd: a datagram to $NOTIFY_SOCKET, when there is one."""

    def __init__(self):
        path = os.environ.get("NOTIFY_SOCKET")
        self._sock = None
        if path:
            addr = "\0" + path[1:] if path.startswith("@") else path
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._addr = addr

    @property
    def active(self) -> bool:
        return self._sock is not None

    def notify(self, state: str) -> None:
        if self._sock is not None:
            try:
                self._sock.sendto(state.encode(), self._addr)
            except OSError:
                pass
