"""``quadfly``: the suite's command line.

    quadfly paper regulation --out DIR    Sec. III-B, figures + metrics.json
    quadfly paper loop --out DIR          Sec. III-C, figures + metrics.json
    quadfly paper notes                   the measurements quoted in docs/paper-notes.md
    quadfly bench sim                     speed of the 1 kHz closed loop and of each core step
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quad_common.config import ConfigError


def _paper(args) -> int:
    from . import paper
    setup = paper.PaperSetup.load(args.vehicle, args.gains, args.scenario)
    out = Path(args.out)
    if args.scenario_name == "regulation":
        m = paper.write_regulation(out, setup, progress=not args.quiet)
        print(json.dumps(m, indent=2))
        ok = all(m[a]["final_error_m"] < 0.01 for a in ("x", "y", "z"))
    else:
        m = paper.write_loop(out, setup, progress=not args.quiet)
        print(json.dumps(m, indent=2))
        ok = m["recovered"] and m["loops_completed"] == setup.scenarios.loop.loop_count
    print(f"figures and metrics.json written to {out}/", file=sys.stderr)
    return 0 if ok else 1


def _notes(args) -> int:
    from . import paper_notes
    paper_notes.main(progress=not args.quiet)
    return 0


def _bench(args) -> int:
    from . import bench
    res = bench.bench_sim(args.seconds)
    bench.print_sim(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadfly", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    pp = sub.add_parser("paper", help="reproduce the paper's simulations (Sec. III)")
    psub = pp.add_subparsers(dest="paper_cmd", required=True)
    for name, text in (("regulation", "Sec. III-B: regulation to (0.1, 0.1, 0.5) m at 1 kHz"),
                       ("loop", "Sec. III-C: rise to 10 m, 4 loops at 5 Hz, recover at 6 m")):
        s = psub.add_parser(name, help=text)
        s.set_defaults(func=_paper, scenario_name=name)
        s.add_argument("--out", required=True, help="output directory for figures and metrics.json")
        s.add_argument("--vehicle", help="params file with the quad_sim section (default config/paper_vehicle.yaml)")
        s.add_argument("--gains", help="params file with the sosm_controller section "
                                       "(default config/paper_gains_1khz.yaml)")
        s.add_argument("--scenario", help="params file with the quadfly_paper section "
                                          "(default config/paper_scenarios.yaml)")
        s.add_argument("--quiet", action="store_true", help="no progress lines")
    s = psub.add_parser("notes", help="print the measurements behind docs/paper-notes.md")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_notes)

    pb = sub.add_parser("bench", help="benchmarks (speed; not tests)")
    bsub = pb.add_subparsers(dest="bench_cmd", required=True)
    s = bsub.add_parser("sim", help="simulated s per wall s of the 1 kHz loop, µs per controller step")
    s.add_argument("--seconds", type=float, default=20.0, help="simulated seconds (default 20)")
    s.add_argument("--json", help="also write the figures to this JSON file")
    s.set_defaults(func=_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError) as e:
        print(f"quadfly: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadfly: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
