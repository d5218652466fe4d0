"""Run by test_sim_process inside a loopback-only namespace: start the simulator
process in lockstep, be its SYNC master for a while, report what came back."""
import json
import subprocess
import sys
import time

import can

from drivers.bus import UDP_MULTICAST_GROUP, BusConfig, open_bus
from drivers.codec import Codec
from firmware.inputs import SOURCES
from hil_sim.sim import NODE_HEARTBEATS

CODEC = Codec()
#: what the nodes answer SYNC k with: every source on its schedule, and our sensor nodes'
#: heartbeats due then (they keep them on the SYNCs); the drives' heartbeats come on their
#: own producer timers (0x1017), which the test checks apart
SENT = [CODEC.specs[n] for n in (*(s.frame for s in SOURCES), *NODE_HEARTBEATS)]


def due(k):
    return sorted(spec.frame_id for spec in SENT if spec.schedule.due(k))

truth, syncs = sys.argv[1], int(sys.argv[2])
with open_bus(BusConfig("udp_multicast", UDP_MULTICAST_GROUP)) as port:
    sim = subprocess.Popen([sys.executable, "-m", "hil_sim", "--scenario", "push_release",
                            "--interface", "udp_multicast", "--clock", "lockstep",
                            "--truth", truth, "--duration", str(syncs * 0.002)],
                           stdout=subprocess.PIPE, text=True)
    assert "hil_sim:" in sim.stdout.readline()
    time.sleep(0.3)
    per_sync = []
    for k in range(syncs):
        port.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False))
        got, deadline = [], time.monotonic() + 1.0
        expected = len(due(k))
        while len(got) < expected and time.monotonic() < deadline:
            msg = port.recv(0.05)
            if msg is not None:
                got.append(msg.arbitration_id)
        while (msg := port.recv(0.02)) is not None:  # and whatever else came (a drive's heartbeat)
            got.append(msg.arbitration_id)
        per_sync.append(sorted(got))
    out, _ = sim.communicate(timeout=20)
print(json.dumps({"per_sync": per_sync, "due": [due(k) for k in range(syncs)],
                  "rc": sim.returncode, "last": out.strip().splitlines()[-1]}))
