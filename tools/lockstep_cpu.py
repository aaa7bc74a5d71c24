#!/usr/bin/env python3
"""CPU seconds per process of one ``quadfly fly`` (lockstep), per simulated second: a benchmark aid
(docs/benchmarks.md, "Where the lockstep mission's time goes"). Wall-clock speed on a shared host is the
load's; the CPU each process spends per simulated second is what a change moves.

    tools/lockstep_cpu.py OUT [quadfly fly args...]      -> prints one JSON line, writes OUT/cpu.json
    QUADFLY=/other/checkout/quadfly tools/lockstep_cpu.py OUT   (the same for another commit: A B A B)

Polls /proc every 0.1 s for the descendants of the quadfly process (utime + stime); the quadfly
process itself (the mission client) is read at the last poll while the sim still ran (its plotting
afterwards is not the flight's)."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK")


def children():
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    s = f.read()
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    cmd = f.read().split(b"\0")
            except OSError:
                continue
            rest = s[s.rindex(")") + 2:].split()
            out[int(d)] = (int(rest[1]), (int(rest[11]) + int(rest[12])) / TICK, cmd)
    return out


def name_of(cmd):
    for a in cmd[:3]:
        b = os.path.basename(a.decode(errors="replace"))
        if b in ("quad_sim", "sosm_controller", "quad_recorder", "quadfly"):
            return b
    return None


def main():
    out = Path(sys.argv[1])
    root = Path(__file__).resolve().parent.parent
    quadfly = os.environ.get("QUADFLY", str(root / "quadfly"))   # another checkout's, for A/B runs
    p = subprocess.Popen([quadfly, "fly", "--out", str(out), "--quiet", *sys.argv[2:]],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cpu, flying = {}, {}
    while p.poll() is None:
        procs = children()
        desc = {p.pid}
        changed = True
        while changed:
            changed = False
            for pid, (ppid, _, _) in procs.items():
                if ppid in desc and pid not in desc:
                    desc.add(pid)
                    changed = True
        seen = {}
        for pid in desc:
            if pid in procs:
                n = name_of(procs[pid][2])
                if n:
                    seen[n] = procs[pid][1]
        cpu.update({k: v for k, v in seen.items() if k != "quadfly"})
        if "quad_sim" in seen and "quadfly" in seen:
            flying["quadfly"] = seen["quadfly"]
        time.sleep(0.1)
    cpu.update(flying)
    s = json.loads((out / "summary.json").read_text())
    sim = s["duration_s"]
    with open("/proc/loadavg") as f:
        load = f.read().split()[0]
    r = {"out": str(out), "result": s["result"], "sim_s": round(sim, 2), "wall_s": round(s["wall_s"], 2),
         "sim_s_per_wall_s": round(s["sim_s_per_wall_s"], 3), "load1": float(load),
         "cpu_s": {k: round(v, 2) for k, v in cpu.items()},
         "cpu_s_per_sim_s": {k: round(v / sim, 4) for k, v in cpu.items()},
         "cpu_total_per_sim_s": round(sum(cpu.values()) / sim, 4)}
    (out / "cpu.json").write_text(json.dumps(r, indent=2) + "\n")
    print(json.dumps(r))


if __name__ == "__main__":
    main()
