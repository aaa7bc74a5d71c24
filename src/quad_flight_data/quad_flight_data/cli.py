"""``quadfly bag ...`` and ``quadplot``: flight data from the command line.

    quadfly bag info BAG                          topics, types, counts, QoS, duration
    quadfly bag salvage BAG [--out DIR]           a clean bag from a killed recording
    quadfly bag rerun BAG --params F [F ...]      the bag through the controller core; differences
    quadfly bag plot BAG [--out DIR]              = quadplot BAG: PNG figures + summary.md
    (recording and timed replay are nodes: quad_recorder, quad_player; see README)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quad_common.config import ConfigError

from .bag_format import BagError


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _info(args) -> int:
    from .bag_reader import Bag
    with Bag(args.bag) as bag:
        dur = (bag.end_ns - bag.start_ns) / 1e9 if bag.message_count else 0.0
        print(f"bag {bag.path}: {bag.message_count} messages, {dur:.3f} s")
        w = max((len(t) for t in bag.topics), default=10)
        for name, t in sorted(bag.topics.items()):
            q = t.offered_qos[0] if t.offered_qos else None
            qs = "-" if q is None else f"{q.reliability.name.lower()}/{q.durability.name.lower()}" + (
                f"/{q.history.name.lower()} {q.depth}" if q.history.name in ("KEEP_LAST", "KEEP_ALL") else "")
            print(f"  {name:<{w}}  {t.count:>7}  {t.msgtype}  [{qs}]")
    return 0


def _salvage(args) -> int:
    from .salvage import salvage
    rep = salvage(args.bag, args.out, progress=_say)
    print(rep.text())
    return 0


def _rerun(args) -> int:
    from quad_common.config import from_params
    from quad_common.params_file import node_params
    from quad_sosm_control.flight_core import ControllerParams
    from .bag_reader import Bag
    from .rerun import rerun
    raw = {k: v for k, v in node_params(args.params, args.node).items() if k != "use_sim_time"}
    params = from_params(ControllerParams, raw, source=f"{args.params} [{args.node}]")
    with Bag(args.bag) as bag:
        rep = rerun(bag, params, args.node, args.tolerance,
                    progress=None if args.quiet else lambda f: _say(f"  replaying: {f * 100:5.1f} %"))
    text = rep.markdown()
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "rerun.md").write_text(text)
        (out / "rerun.json").write_text(json.dumps(rep.as_dict(), indent=2))
        _say(f"rerun.md and rerun.json written to {out}/")
    return 0 if (rep.identical or not args.expect_identical) else 1


def plot_dir(bag_path: str | Path, out: str | Path | None) -> Path:
    """Where the figures of a bag go: ``out``, else ``BAG_plots`` next to the bag."""
    return Path(out) if out else Path(bag_path).with_name(Path(bag_path).name + "_plots")


def plot_bag(bag_path: str | Path, out: str | Path | None = None, phases=None, quiet: bool = False,
             origin_s: float | None = None) -> dict:
    """Figures, summary.md and summary.json of a bag. ``phases`` (mission phases) and ``origin_s`` (t = 0
    on the bag's clock: ``quadfly fly``'s arm request) put the figures on the time base of a flight's
    summary; the summary's ``figures`` says what each figure's time axis shows."""
    from . import flight_log, plots
    from .bag_reader import Bag
    out = plot_dir(bag_path, out)
    with Bag(bag_path) as bag:
        if not quiet:
            _say(f"reading {bag.path} ({bag.message_count} messages)")
        log = flight_log.load(bag, origin_s)
    for w in log.warnings:
        _say(f"warning: {w}")
    index: dict = {}
    files = plots.figures(log, out, phases, index)
    m = flight_log.metrics(log)
    m.update(time_origin=log.origin, figures=index)
    (out / "summary.md").write_text(flight_log.summary_markdown(m, [f.name for f in files]))
    (out / "summary.json").write_text(json.dumps(m, indent=2))
    if not quiet:
        _say(f"{len(files)} figures, summary.md and summary.json written to {out}/")
    return m


def _plot(args) -> int:
    plot_bag(args.bag, args.out, quiet=args.quiet)
    print(plot_dir(args.bag, args.out).joinpath("summary.md").read_text())
    return 0


def add_commands(sub) -> None:
    """The ``bag`` command group, for quadfly's parser."""
    pb = sub.add_parser("bag", help="flight data: info, salvage, rerun through the controller, plot")
    bsub = pb.add_subparsers(dest="bag_cmd", required=True)
    s = bsub.add_parser("info", help="topics, types, counts and offered QoS of a bag")
    s.add_argument("bag")
    s.set_defaults(func=_info)
    s = bsub.add_parser("salvage", help="a clean, readable bag from what a killed recorder left")
    s.add_argument("bag", help="bag directory (or one .mcap/.db3 file)")
    s.add_argument("--out", help="output bag (default BAG_salvaged); never the input")
    s.set_defaults(func=_salvage)
    s = bsub.add_parser("rerun", help="replay a bag through the controller core and compare the commands")
    s.add_argument("bag")
    s.add_argument("--params", nargs="+", required=True, help="controller params file(s), as for the node")
    s.add_argument("--node", default="sosm_controller", help="controller node name (params section, topics)")
    s.add_argument("--tolerance", type=float, default=0.0, help="a difference above this is a divergence")
    s.add_argument("--out", help="also write rerun.md and rerun.json here")
    s.add_argument("--expect-identical", action="store_true", help="exit 1 unless every command is reproduced")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_rerun)
    s = bsub.add_parser("plot", help="PNG figures and summary.md of a bag (same as quadplot)")
    _plot_args(s)


def _plot_args(s) -> None:
    s.add_argument("bag")
    s.add_argument("--out", help="output directory (default BAG_plots)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_plot)


def run(args) -> int:
    try:
        return args.func(args)
    except (BagError, ConfigError, FileNotFoundError) as e:
        _say(f"error: {e}")
        return 2


def plot_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="quadplot", description="PNG figures and a summary of a bag of the suite")
    _plot_args(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(plot_main())
