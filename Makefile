# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NETNS  ?= crane-bench

.PHONY: tune-fusion soak test-loaded runtime-deps experiments failure-table setup sysdeps run test busload bench-codec bench-cycle bench-sim bench-realtime bench-replay mutants install-service vcan netns-up netns-down uml-run clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[test,plot]'
	touch $(STAMP)

# Debian packages for the test buses: user-mode Linux with its CAN modules,
# insmod, and iproute2 for network namespaces. Installed only when absent and root.
sysdeps:
	@missing=""; \
	command -v linux  >/dev/null 2>&1 || missing="$$missing user-mode-linux"; \
	command -v insmod >/dev/null 2>&1 || missing="$$missing kmod"; \
	command -v ip     >/dev/null 2>&1 || missing="$$missing iproute2"; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "not installing$$missing (needs root and apt-get): the tests that need them will skip"; \
	  fi; \
	fi

run: setup sysdeps
	$(BIN)/python -m hil_sim.bench --scenario demo --out build/run

# The suite in two passes: what runs simulations in one process (lockstep, deterministic) on
# $(WORKERS) pytest-xdist workers; then, one at a time, what starts the programs as deployed
# (real-time loops, namespaces, user-mode Linux, the benches, the command lines), which want the
# cores (the real-time HIL runs last). The user-mode Linux lockstep batch (deterministic, about
# six minutes) starts before the first pass, beside it (tests/early.py), and the second pass
# takes its result from $(EARLY_DIR). WORKERS=0: the first pass in one process.
WORKERS ?= 2
SERIAL_TESTS := tests/test_back2back.py tests/test_benches.py tests/test_cli_bad_input.py tests/test_live_loop.py \
                tests/test_sim_process.py tests/test_hil.py

EARLY_DIR := build/test/early

test: setup sysdeps
	$(BIN)/ruff check .
	@rc=0; rm -rf $(EARLY_DIR); mkdir -p $(EARLY_DIR); \
	$(BIN)/python tests/early.py --out $(EARLY_DIR) tests/test_hil.py >$(EARLY_DIR)/log 2>&1 & early=$$!; \
	$(BIN)/python -m pytest -q --durations=15 -n $(WORKERS) --dist loadgroup $(addprefix --ignore=,$(SERIAL_TESTS)) || rc=$$?; \
	CRANE_EARLY_DIR=$(EARLY_DIR) $(BIN)/python -m pytest -q --durations=10 $(SERIAL_TESTS) || rc=$$?; \
	kill $$early 2>/dev/null; wait; \
	exit $$rc

# The fusion method's confidences from data: each vertical term against the simulator's truth
tune-fusion: setup
	$(BIN)/python -m hil_sim.experiments.fusion_tuning --out build/fusion

busload: setup
	$(BIN)/python -m drivers.busload

bench-codec: setup
	$(BIN)/python tests/bench/bench_codec.py --out build/bench/codec.json

bench-cycle: setup
	$(BIN)/python tests/bench/bench_cycle.py --out build/bench/cycle.json

bench-sim: setup
	$(BIN)/python tests/bench/bench_sim.py --out build/bench/sim.json

bench-replay: setup
	$(BIN)/python tests/bench/bench_replay.py --out build/bench/replay.json

bench-realtime: setup sysdeps
	$(BIN)/python tests/bench/bench_realtime.py --out build/bench/realtime.json

# Both programs for 10 minutes under SCHED_FIFO, with the host's steal time: build/bench/soak.json
soak: setup sysdeps
	$(BIN)/python tests/bench/soak.py --out build/bench/soak.json

# The real-time HIL tests ten times in a row while two busy processes load both cores
test-loaded: setup sysdeps
	$(BIN)/python tests/bench/loaded.py --runs 10

# A real vcan0 (needs root and a kernel with vcan; not these CI machines).
vcan:
	ip link show vcan0 >/dev/null 2>&1 || { modprobe vcan 2>/dev/null; ip link add dev vcan0 type vcan; }
	ip link set up vcan0

netns-up: setup
	$(BIN)/python -m drivers.netns up $(NETNS)

netns-down: setup
	$(BIN)/python -m drivers.netns down $(NETNS)

# make uml-run CMD='.venv/bin/python -m drivers.selftest --spawn-echo'
uml-run: setup sysdeps
	$(BIN)/python -m drivers.uml -- $(CMD)

clean:
	rm -rf build .pytest_cache

# What the crane PC runs, without matplotlib: filterpy declares it for its plotting
# helpers, which the firmware never imports, so filterpy goes in without its
# declared dependencies and with the one it does use (scipy); the rest as pyproject.toml says.
VENV_PIP ?= $(BIN)/pip
runtime-deps:
	$(VENV_PIP) install --quiet --disable-pip-version-check --no-deps filterpy
	$(VENV_PIP) install --quiet --disable-pip-version-check scipy $$($(PYTHON) -c "import tomllib; \
	  print(' '.join(d for d in tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies'] \
	  if not d.startswith('filterpy')))")

# Deployment on a crane PC (root): the project in $(PREFIX) with its own venv, the
# configuration in /etc/crane-assist, the templated systemd unit crane-firmware@.service,
# enabled as the instance of the configured [bus] channel (crane-firmware@can0 by
# default; CHANNEL=can1 to name another). That interface must be set up (e.g. a
# systemd-networkd .network file with [CAN] BitRate=1000000).
PREFIX ?= /opt/crane-assist
UNIT_DIR ?= /etc/systemd/system
install-service:
	install -d $(PREFIX) /etc/crane-assist
	cp -r dbc drivers firmware hil_sim pyproject.toml README.md $(PREFIX)/
	$(PYTHON) -m venv $(PREFIX)/.venv
	$(MAKE) --no-print-directory runtime-deps VENV_PIP=$(PREFIX)/.venv/bin/pip
	$(PREFIX)/.venv/bin/pip install --quiet --disable-pip-version-check --no-deps $(PREFIX)
	[ -f /etc/crane-assist/firmware.toml ] || install -m 0644 firmware/config/default.toml /etc/crane-assist/firmware.toml
	install -m 0644 firmware/deploy/crane-firmware@.service $(UNIT_DIR)/crane-firmware@.service
	@channel="$(CHANNEL)"; \
	[ -n "$$channel" ] || channel=$$($(PREFIX)/.venv/bin/python -c "from firmware import config; \
	  print(config.load('/etc/crane-assist/firmware.toml').bus.channel)") || exit 1; \
	systemd-analyze verify $(UNIT_DIR)/crane-firmware@$$channel.service || exit 1; \
	if [ -f $(UNIT_DIR)/crane-firmware.service ]; then \
	  echo "an earlier, untemplated unit is installed: systemctl disable --now crane-firmware; rm $(UNIT_DIR)/crane-firmware.service"; \
	fi; \
	if [ -d /run/systemd/system ]; then systemctl daemon-reload; echo "now: systemctl enable --now crane-firmware@$$channel"; fi

# Mutation testing of the safety code (mutmut, [tool.mutmut] in pyproject.toml; not in make test or CI):
# two workers, niced; build/mutants/REPORT.md and mutants.json (survivors with their diffs)
mutants: setup
	$(BIN)/python -c "import mutmut" 2>/dev/null || $(BIN)/pip install --quiet --disable-pip-version-check -e '.[test,plot,dev]'
	rm -rf mutants
	-nice -n 19 $(BIN)/mutmut run --max-children 2
	$(BIN)/python tests/mutants_report.py --out build/mutants

# The paper's experiments E1-E7 and ours beyond them: build/experiments/{results.json,REPORT.md,*.png}
experiments: setup
	$(BIN)/python -m hil_sim.experiments --out build/experiments

# every failure of every source in every mode, in lockstep: the README's failure table
failure-table: setup
	$(BIN)/python -m hil_sim.experiments.failures --out build/bench/failures.json
