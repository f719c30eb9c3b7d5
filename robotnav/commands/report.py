"""``robotnav report FILE.mcap --plot OUT.png``: plot a recorded run (a recording or a black box)."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("report", help="plot a recorded run (MCAP): map, plans, driven path, people")
    p.add_argument("recording", metavar="FILE.mcap", help="a recording made with --record or a black box")
    p.add_argument("--plot", metavar="OUT.png", required=True, help="where to write the plot")
    return p


def run(args) -> int:
    import pathlib

    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import PLOT_SUFFIXES, check_output, writing
    from robotnav.telemetry.trace import trace_from_mcap

    src = pathlib.Path(args.recording)
    if not src.is_file():
        raise UsageError(f"{src}: no such recording")
    out = check_output(args.plot, "--plot", PLOT_SUFFIXES)
    assert out is not None
    trace = trace_from_mcap(src)
    from robotnav.report.plot import plot_trace  # h18b's plot of a RunTrace

    with writing(out, "--plot"):
        plot_trace(trace, out)
    print(f"{trace.title}\nwrote {out}")
    return 0
