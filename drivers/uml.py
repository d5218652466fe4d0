"""Run a command under user-mode Linux, where a real vcan0 exists.

    python -m drivers.uml [--timeout S] -- COMMAND...

For kernels without CAN support (SPEC section 12): Debian's user-mode-linux
kernel has the CAN modules. It boots with the host filesystem as its root,
loads can, can-raw, can-dev and vcan, creates vcan0, runs the command in the
current directory with the current environment, and powers off. The command's
exit status and output come back through files on the host filesystem, since
the status of ``linux`` itself does not carry it.

Two work-arounds for hosts whose CPUs have large XSAVE areas (AVX-512, AMX),
found on the CI machines: this UML kernel saves only 832 bytes of extended
state, so the host refuses its PTRACE_SETREGSET ("ptrace set fp regs failed",
then a kernel panic). A seccomp filter on the ``linux`` process makes its
NT_X86_XSTATE register-set requests fail, so it falls back to the plain
FXSAVE area; and since that area holds no AVX state, the guest's glibc is
told not to use AVX (GLIBC_TUNABLES), or its string functions go wrong.
numpy is told the same through NPY_DISABLE_CPU_FEATURES. Other code that
dispatches to AVX by itself would need the same.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import shlex
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

MODULES = ("net/can/can.ko", "net/can/can-raw.ko", "drivers/net/can/dev/can-dev.ko",
           "drivers/net/can/vcan.ko")
MODULE_ROOT = Path("/usr/lib/uml/modules")
#: numpy dispatches to AVX2/AVX-512 kernels by itself; in the guest their state is
#: not preserved either (seen: log(2) raising divide-by-zero), so it is told not to
NUMPY_DISABLED = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"
GLIBC_TUNABLES = ("glibc.cpu.hwcaps=-AVX512F,-AVX512VL,-AVX512BW,-AVX512DQ,-AVX512CD,"
                  "-AVX2,-AVX,-FMA,-EVEX,-AVX_Fast_Unaligned_Load")


@dataclass(frozen=True)
class UmlResult:
    returncode: int
    stdout: str
    stderr: str
    console: str


def available() -> tuple[bool, str]:
    if shutil.which("linux") is None:
        return False, "user-mode Linux ('linux', Debian package user-mode-linux) is not installed"
    if not MODULE_ROOT.is_dir() or not any(MODULE_ROOT.iterdir()):
        return False, f"no user-mode Linux modules under {MODULE_ROOT}"
    if shutil.which("insmod") is None:
        return False, "insmod (Debian package kmod) is not installed"
    return True, ""


def _deny_xstate_regset() -> None:
    """seccomp: ptrace(PTRACE_GETREGSET|PTRACE_SETREGSET, pid, NT_X86_XSTATE) -> EIO."""
    ld_abs, jeq, ret = 0x20, 0x15, 0x06
    ins = lambda code, k, jt=0, jf=0: struct.pack("HBBI", code, jt, jf, k)  # noqa: E731
    program = b"".join([
        ins(ld_abs, 4), ins(jeq, 0xC000003E, 0, 7),       # arch x86_64, else allow
        ins(ld_abs, 0), ins(jeq, 101, 0, 5),              # nr == ptrace, else allow
        ins(ld_abs, 32), ins(jeq, 0x202, 0, 3),           # args[2] == NT_X86_XSTATE
        ins(ld_abs, 16), ins(jeq, 0x4204, 2, 0), ins(jeq, 0x4205, 1, 0),
        ins(ret, 0x7FFF0000),                             # SECCOMP_RET_ALLOW
        ins(ret, 0x00050000 | 5),                         # SECCOMP_RET_ERRNO | EIO
    ])

    class SockFprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]

    libc = ctypes.CDLL(None, use_errno=True)
    buf = ctypes.create_string_buffer(program)
    prog = SockFprog(len(program) // 8, ctypes.addressof(buf))
    if libc.prctl(38, 1, 0, 0, 0) != 0:  # PR_SET_NO_NEW_PRIVS
        os._exit(120)
    if libc.prctl(22, 2, ctypes.byref(prog), 0, 0) != 0:  # PR_SET_SECCOMP, FILTER
        os._exit(121)


def _init_script(workdir: Path, argv: list[str], cwd: str, env: dict[str, str]) -> str:
    exports = "\n".join(f"export {k}={shlex.quote(v)}" for k, v in env.items()
                        if k.isidentifier())
    loads = "\n".join(f'insmod "$M/kernel/{m}" || fail "insmod {m}"' for m in MODULES)
    return f"""#!/bin/sh
out={shlex.quote(str(workdir))}
fail() {{ echo "uml: $1" >> "$out/stderr"; echo 125 > "$out/rc"; poweroff -f; }}
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t tmpfs tmpfs /run 2>/dev/null
mount -t tmpfs tmpfs /dev/shm 2>/dev/null
{exports}
export GLIBC_TUNABLES={shlex.quote(GLIBC_TUNABLES)}
export NPY_DISABLE_CPU_FEATURES={shlex.quote(NUMPY_DISABLED)}
M="{MODULE_ROOT}/$(uname -r)"
{loads}
ip link add dev vcan0 type vcan || fail "ip link add vcan0"
ip link set up vcan0 || fail "ip link set up vcan0"
ip link set lo up
cd {shlex.quote(cwd)} || fail "cd"
{shlex.join(argv)} > "$out/stdout" 2> "$out/stderr" < /dev/null
echo $? > "$out/rc"
sync
poweroff -f
"""


def run(argv: list[str], timeout_s: float = 600, mem: str = "1G",
        cwd: str | None = None, on_start=None) -> UmlResult:
    """Run ``argv`` under user-mode Linux with vcan0 up; the host filesystem is shared.
    ``on_start(pid)``: called with the guest's process group once it runs (to kill it
    from another thread)."""
    ok, why = available()
    if not ok:
        raise RuntimeError(why)
    cwd = cwd or os.getcwd()
    env = {k: v for k, v in os.environ.items()
           if k not in ("GLIBC_TUNABLES", "NPY_DISABLE_CPU_FEATURES", "PWD", "OLDPWD")}
    with tempfile.TemporaryDirectory(prefix="uml-", dir="/tmp") as tmp:
        workdir = Path(tmp)
        script = workdir / "init.sh"
        script.write_text(_init_script(workdir, argv, cwd, env))
        script.chmod(0o755)
        boot = ["linux", f"mem={mem}", "rootfstype=hostfs", "rw", f"init={script}",
                "con=null", "con0=fd:0,fd:1"]
        # its own session, so that on a time-out the whole guest (UML runs as
        # several host processes) can be killed, not just the first of them
        proc = subprocess.Popen(boot, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, preexec_fn=_deny_xstate_regset,
                                start_new_session=True)
        if on_start is not None:
            on_start(proc.pid)
        try:
            out, _ = proc.communicate(timeout=timeout_s)
            console = out.decode(errors="replace")
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
            console = out.decode(errors="replace") + "\n[uml: timed out]"
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # anything the guest left behind
            except ProcessLookupError:
                pass
        rc_file = workdir / "rc"
        read = lambda n: (workdir / n).read_text(errors="replace") if (workdir / n).exists() else ""  # noqa: E731
        rc = int(rc_file.read_text().strip() or 125) if rc_file.exists() else 125
        stderr = read("stderr")
        if not rc_file.exists():
            stderr += "\numl: the command did not finish (see the console output)"
        return UmlResult(rc, read("stdout"), stderr, console)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.uml", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timeout", type=float, default=600, help="seconds (default 600)")
    parser.add_argument("--mem", default="1G", help="guest memory (default 1G)")
    parser.add_argument("--console", action="store_true", help="print the kernel console too")
    parser.add_argument("command", nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command given")
    try:
        result = run(command, timeout_s=args.timeout, mem=args.mem)
    except RuntimeError as exc:
        print(f"uml: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(result.stdout)
    sys.stderr.write(result.stderr)
    if args.console or result.returncode == 125:
        sys.stderr.write(result.console[-4000:])
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
