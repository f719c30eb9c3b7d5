"""Write ``config/foxglove/robotnav.json``, the Foxglove layout for robotnav's channels.

Built with the Foxglove SDK's layout classes (``foxglove.layouts``), so the file follows the
format Foxglove imports (Layouts → Import). Run it again after changing the channels:

    .venv/bin/python tools/foxglove_layout.py
"""

from __future__ import annotations

import json
import pathlib

import foxglove.layouts as fl

OUT = pathlib.Path(__file__).resolve().parents[1] / "config" / "foxglove" / "robotnav.json"


def layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(config=fl.ThreeDeeConfig(
        follow_tf="map", fixed_frame="map", follow_mode="follow-none",
        topics={
            "/map": fl.BaseRendererGridTopicSettings(visible=True, draw_behind=True),
            "/costmap": fl.BaseRendererGridTopicSettings(visible=False),
            "/scan": fl.BaseRendererLaserScanTopicSettings(visible=True, point_size=3),
            "/plan": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.04),
            "/pose": fl.BaseRendererPoseTopicSettings(visible=True),
            "/local_goal": fl.BaseRendererPoseTopicSettings(visible=True),
            "/truth/pose": fl.BaseRendererPoseTopicSettings(visible=True),
            "/dwa": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/tracks": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/truth/obstacles": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        }))
    speeds = fl.PlotPanel(config=fl.PlotConfig(paths=[
        fl.PlotSeries(value="/cmd_vel.safe.vx", id="vx"),
        fl.PlotSeries(value="/cmd_vel.safe.vy", id="vy"),
        fl.PlotSeries(value="/cmd_vel.safe.wz", id="wz"),
        fl.PlotSeries(value="/cmd_vel.requested.vx", id="vx requested"),
    ]))
    timing = fl.PlotPanel(config=fl.PlotConfig(paths=[
        fl.PlotSeries(value="/diagnostics.cycle_ms", id="cycle ms"),
        fl.PlotSeries(value="/diagnostics.telemetry_dropped", id="telemetry dropped"),
    ]))
    logs = fl.LogPanel(config=fl.LogConfig())
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=speeds),
        fl.SplitItem(proportion=1, content=timing),
        fl.SplitItem(proportion=1, content=logs),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d),
        fl.SplitItem(proportion=1, content=right),
    ]))


def main() -> None:
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(json.loads(layout().to_json()), indent=2) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
