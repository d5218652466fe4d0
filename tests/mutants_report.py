"""The report of `make mutants`: mutmut's results (mutants/*.meta) as
build/mutants/REPORT.md and build/mutants/mutants.json.

Per module: mutants total, killed, survived, timeout (and any other state mutmut
gives: no tests, suspicious, not checked), the score (killed and timed out over
those checked), and every survivor with its diff. Run from the project's root
after `mutmut run`; `--equivalent FILE` names the survivors judged equivalent
(one `name: why` a line) so the report says so next to them.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from mutmut.configuration import config
from mutmut.mutation.data import SourceFileMutationData
from mutmut.mutation.diff_apply import get_diff_for_mutant
from mutmut.stats import status_by_exit_code

DETECTED = ("killed", "timeout")


def _other_results(roots: list[Path], path: Path) -> dict[str, int]:
    """Results of the same mutants from other passes (each a project directory whose
    mutants/ ran a subset of them with its own test selection)."""
    found = {}
    for root in roots:
        meta = root / "mutants" / (str(path) + ".meta")
        if meta.exists():
            for name, code in json.loads(meta.read_text()).get("exit_code_by_key", {}).items():
                if code is not None:
                    found[name] = code
    return found


def collect(also: list[Path] = ()) -> list[dict]:
    modules = []
    for pattern in config().only_mutate:
        path = Path(pattern)
        data = SourceFileMutationData(path=path)
        data.load()
        other = _other_results(list(also), path)
        mutants = []
        for name, code in sorted(data.exit_code_by_key.items()):
            if code is None and name in other:
                code = other[name]
            status = status_by_exit_code[code]
            entry = {"name": name, "status": status, "exit_code": code}
            if status not in DETECTED:
                try:
                    entry["diff"] = get_diff_for_mutant(name, path=path)
                except Exception as exc:  # a mutant mutmut cannot show: say so, do not stop
                    entry["diff"] = f"(no diff: {exc})"
            mutants.append(entry)
        counts = Counter(m["status"] for m in mutants)
        checked = sum(v for k, v in counts.items() if k in DETECTED or k == "survived")
        detected = sum(counts[k] for k in DETECTED)
        modules.append({"module": str(path), "total": len(mutants), "killed": counts["killed"],
                        "survived": counts["survived"], "timeout": counts["timeout"],
                        "other": {k: v for k, v in counts.items() if k not in (*DETECTED, "survived")},
                        "score": detected / checked if checked else None, "mutants": mutants})
    return modules


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("build/mutants"))
    ap.add_argument("--equivalent", type=Path, default=Path("tests/mutants_equivalent.txt"))
    ap.add_argument("--also", type=Path, action="append", default=[],
                    help="another pass's project directory: its results fill the mutants this one did not run")
    args = ap.parse_args(argv)
    if not Path("mutants").is_dir():
        print("no mutants/ here: run `mutmut run` first (make mutants)", file=sys.stderr)
        return 2
    why = {}
    if args.equivalent.exists():
        for line in args.equivalent.read_text().splitlines():
            if line.strip() and not line.startswith("#"):
                name, _, reason = line.partition(":")
                why[name.strip()] = reason.strip()
    modules = collect(args.also)
    for m in modules:
        for mu in m["mutants"]:
            if mu["status"] == "survived" and mu["name"] in why:
                mu["equivalent"] = why[mu["name"]]
    for m in modules:
        m["equivalent"] = sum(1 for mu in m["mutants"] if mu["status"] == "survived" and "equivalent" in mu)
    total = {k: sum(m[k] for m in modules) for k in ("total", "killed", "survived", "timeout", "equivalent")}
    checked = total["killed"] + total["timeout"] + total["survived"]
    total["score"] = (total["killed"] + total["timeout"]) / checked if checked else None
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "mutants.json").write_text(json.dumps({"overall": total, "modules": modules}, indent=1))

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f} %"

    lines = ["# Mutation testing (mutmut)", "",
             "Score: (killed + timeout) / (killed + timeout + survived).", "",
             "Survivors judged equivalent (tests/mutants_equivalent.txt, each with its reason) are counted "
             "among the survivors; the last column leaves them out.", "",
             "| module | total | killed | survived | of which equivalent | timeout | other | score "
             "| score without the equivalent |", "|---|---|---|---|---|---|---|---|---|"]

    def score_without(m):
        detected = m["killed"] + m["timeout"]
        checked = detected + m["survived"] - m["equivalent"]
        return detected / checked if checked else None
    for m in modules:
        other = ", ".join(f"{k} {v}" for k, v in m["other"].items()) or "-"
        lines.append(f"| {m['module']} | {m['total']} | {m['killed']} | {m['survived']} | {m['equivalent']} "
                     f"| {m['timeout']} | {other} | {pct(m['score'])} | {pct(score_without(m))} |")
    lines.append(f"| **all** | {total['total']} | {total['killed']} | {total['survived']} | {total['equivalent']} "
                 f"| {total['timeout']} | | {pct(total['score'])} | {pct(score_without(total))} |")
    for m in modules:
        left = [mu for mu in m["mutants"] if mu["status"] not in DETECTED]
        if not left:
            continue
        lines += ["", f"## {m['module']}: not detected ({len(left)})"]
        for mu in left:
            note = f" (equivalent: {mu['equivalent']})" if "equivalent" in mu else ""
            lines += ["", f"### {mu['name']}: {mu['status']}{note}", "", "```diff", mu.get("diff", ""), "```"]
    (args.out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print(f"{args.out / 'REPORT.md'}: {total['total']} mutants, {total['killed']} killed, "
          f"{total['survived']} survived, {total['timeout']} timeout, score {pct(total['score'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
