"""``robotnav check-config FILE``: validate a robot config and print the resolved values."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("check-config", help="validate a config file and print the resolved values")
    p.add_argument("file", help="robot configuration YAML or a bundled name (robot, sim)")
    return p


def run(args) -> int:
    import yaml

    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.core.configschema import to_plain

    cfg = load_config(resources.resolve("config", args.file, "config"))
    plain = to_plain(cfg)
    for fam in ("lidar", "imu", "motors"):
        d = plain["drivers"][fam]
        plain["drivers"][fam] = {"backend": d["backend"], **d["params"]}
    print(f"# {args.file}: valid")
    print(yaml.safe_dump(plain, sort_keys=False), end="")
    return 0
