"""Regenerate the golden regression data (on purpose, after a deliberate change):

    python tests/data/golden/make_golden.py

1. a HIL run (hil_coop, simulator and firmware as two processes, real time over
   udp_multicast in a private namespace; root needed) with the firmware's black box on:
   hil_coop.log.gz and its hil_coop.meta.json;
2. the offline replay of that trace with the site configuration it ran (site.toml: the
   shipped one, commissioned):
   hil_coop.signals.csv.gz, the golden per-cycle signals.
"""
import gzip
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent.parent
sys.path.insert(0, str(ROOT))

from drivers import netns  # noqa: E402
from drivers.bus import UDP_MULTICAST_GROUP  # noqa: E402
from hil_sim.bench import run_pair  # noqa: E402


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cfg = tmp / "record.toml"
        trace = tmp / "hil_coop.log"
        # (both programs under SCHED_FIFO as deployed, so a busy machine does not stall
        # the recording into faults: the service section does not change what is computed)
        cfg.write_text((HERE / "site.toml").read_text()
                       + f'\n[blackbox]\nenabled = true\npath = "{trace}"\nmax_bytes = 100000000\n'
                       + '\n[service]\nrealtime_priority = 80\nlock_memory = true\n')
        with netns.namespace("crane-golden") as ns:
            run = run_pair(str(ROOT / "tests/data/scenarios/hil_coop.toml"), tmp / "run", "udp_multicast",
                           UDP_MULTICAST_GROUP, config=str(cfg), prefix=netns.exec_argv(ns, []), sim_priority=79)
        print(run.firmware_out, end="")
        if "faults: none" not in run.firmware_out:
            print("make_golden: the recorded run faulted; not a golden run")
            return 1
        with open(trace, "rb") as src, gzip.open(HERE / "hil_coop.log.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
        shutil.copy(tmp / "hil_coop.meta.json", HERE / "hil_coop.meta.json")
    signals = HERE / "hil_coop.signals.csv"
    rc = subprocess.call([sys.executable, "-m", "firmware.replay", "offline", str(HERE / "hil_coop.log.gz"),
                          "--config", str(HERE / "site.toml"), "--signals", str(signals), "--tolerance", "0"],
                         cwd=ROOT)
    with open(signals, "rb") as src, gzip.GzipFile(str(signals) + ".gz", "wb", mtime=0) as dst:
        shutil.copyfileobj(src, dst)
    signals.unlink()
    return rc


if __name__ == "__main__":
    sys.exit(main())
