"""``robotnav replay FILE.mcap``: run a recording's sensor data through the stack again.

    robotnav replay run.mcap [--config FILE] [--json OUT] [--record OUT.mcap]

Deterministic, on the recorded clock; reports how the replayed estimate and commands differ from
the recorded ones (with ``--config``, what a parameter change would have done).
"""

from __future__ import annotations

import json


def add_parser(sub):
    p = sub.add_parser("replay", help="replay a recording (MCAP) through localisation, perception and navigation")
    p.add_argument("recording", metavar="FILE.mcap", help="a recording made with --record or a black box")
    p.add_argument("--config", help="run with this configuration instead of the recorded one")
    p.add_argument("--json", metavar="OUT", help="write the comparison as JSON")
    p.add_argument("--record", metavar="OUT.mcap", help="record the replayed run")
    return p


def run(args) -> int:
    import pathlib

    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import check_output, write_output
    from robotnav.telemetry.replay import replay

    src = pathlib.Path(args.recording)
    if not src.is_file():
        raise UsageError(f"{src}: no such recording")
    json_out = check_output(args.json, "--json")
    rec_out = check_output(args.record, "--record", (".mcap",))
    if rec_out is not None and rec_out.resolve() == src.resolve():
        raise UsageError("--record: would overwrite the recording being replayed")
    res = replay(src, config=args.config, record=rec_out)
    print(f"replayed {res['cycles']} cycles ({res['t_start_s']:.2f}-{res['t_end_s']:.2f} s) of {src}: "
          f"pose differs by at most {res['pose_diff_m_max'] * 1e3:.3f} mm "
          f"(mean {res['pose_diff_m_mean'] * 1e3:.3f} mm, yaw {res['yaw_diff_rad_max']:.2e} rad), "
          f"commands by at most {res['cmd_diff_max']:.3g}, {res['status_mismatches']} status mismatches; "
          f"outcome {res['outcome'] or 'none'}; wall {res['wall_s']:.2f} s")
    if res["first_divergence_t_s"] is not None:
        print(f"  first divergence at t = {res['first_divergence_t_s']:.2f} s")
    if json_out is not None:
        print(f"wrote {write_output(json_out, json.dumps(res, indent=2) + chr(10), '--json')}")
    if rec_out is not None:
        print(f"wrote {rec_out}")
    return 0
