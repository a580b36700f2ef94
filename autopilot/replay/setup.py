"""What a re-run starts the vehicle with: the config and parameters of the run, or a guess.

- Our logs with a start record (autopilot/tlog_sidecars.py): exactly what the
  run started with (every parameter, the estimator's config, the links' lockstep).
- Our older logs: the repository's configs/autopilot.toml and the parameter
  defaults, each parameter the log shows the vehicle sending (PARAM_VALUE) at the
  first value it sent; said, since a parameter set before that is not known.
- Other people's logs: the estimator configured for their vehicle from the log
  (autopilot/replay/foreign.py), the parameter defaults, the log's system id.

Then the what-if changes (`--param NAME=VALUE`) on top, each checked against
the parameter table: an unknown name or a value outside its range is a
`WhatIfError` (one line, exit 2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.config import AutopilotConfig, LinkConfig, load_config
from autopilot.gcs.wire import char_field
from autopilot.params import PARAMETERS, Params
from autopilot.replay.feed import FC, Feed
from autopilot.replay.foreign import foreign_estimator
from autopilot.replay.load import LoadedLog
from drivers.errors import JetpilotError

_KNOWN = {spec.name: spec for spec in PARAMETERS}


class WhatIfError(JetpilotError):
    """A `--param` that names no parameter, or a value it cannot take."""


@dataclass(frozen=True)
class Setup:
    config: AutopilotConfig
    params: dict[str, float]  # the starting values (before the what-if changes)
    source: str  # "start record", "defaults and the log's PARAM_VALUEs", "foreign vehicle"
    assumptions: tuple[str, ...]  # what was not in the log and was assumed, one line each

    def make_params(self, changes: Sequence[tuple[str, float]] = ()) -> Params:
        values = dict(self.params)
        values.update(changes)
        return Params(overrides=values)


def parse_changes(texts: Sequence[str]) -> list[tuple[str, float]]:
    """`NAME=VALUE` strings as checked (name, value) pairs; WhatIfError names a bad one."""
    out: list[tuple[str, float]] = []
    for text in texts:
        name, sep, value_text = text.partition("=")
        name = name.strip().upper()
        if not sep or not name:
            raise WhatIfError(f"--param {text!r}: expected NAME=VALUE, e.g. HDG_KP=2.5")
        spec = _KNOWN.get(name)
        if spec is None:
            raise WhatIfError(f"--param {text!r}: no parameter {name} (python -m autopilot.params)")
        try:
            value = float(value_text)
        except ValueError:
            raise WhatIfError(f"--param {text!r}: {value_text.strip()!r} is not a number") from None
        reason = spec.check(value)
        if reason is not None:
            raise WhatIfError(f"--param {text!r}: {reason}")
        out.append((name, value))
    return out


def setup(log: LoadedLog, feed: Feed) -> Setup:
    start = log.start
    if start is not None:
        params = {name: value for name, value in start.params.items() if name in _KNOWN}
        unknown = sorted(set(start.params) - set(params))
        assumptions = [
            f"start record: {name} is not a parameter here, left out" for name in unknown
        ]
        refused = [n for n, v in params.items() if _KNOWN[n].check(v) is not None]
        for name in refused:
            assumptions.append(f"start record: {name} = {params.pop(name)} refused, default used")
        return Setup(start.config, params, "start record", tuple(assumptions))
    if log.origins.simulators or feed.kind != FC:
        return _older_log_of_ours(log)
    estimator, assumptions = foreign_estimator(log, feed)
    sysid = feed.fc_source[0] if feed.fc_source is not None else 1
    config = AutopilotConfig(
        links=LinkConfig(sensors="fc", actuators="servo", fc="replay", sysid=sysid),
        estimator=estimator,
        source="a foreign vehicle's log",
    )
    return Setup(
        config,
        {"SYSID_THISMAV": float(sysid)},
        "foreign vehicle",
        ("parameters: this project's defaults (the log's vehicle is not ours)", *assumptions),
    )


def _older_log_of_ours(log: LoadedLog) -> Setup:
    config = load_config()
    config = dataclasses.replace(config, links=dataclasses.replace(config.links, lockstep=True))
    params = dict(config.params)
    first: dict[str, float] = {}
    vehicle = log.origins.vehicle
    for _k, msg in log.index.of("PARAM_VALUE"):
        if vehicle is not None and msg.get_srcSystem() << 8 | msg.get_srcComponent() != vehicle:
            continue
        name = char_field(msg.param_id)
        if name in _KNOWN and name not in first and _KNOWN[name].check(msg.param_value) is None:
            first[name] = float(msg.param_value)
    params.update(first)
    return Setup(
        config,
        params,
        "defaults and the log's PARAM_VALUEs",
        (
            "no start record beside the log (written since the re-run exists): "
            f"{config.source} assumed, in lockstep",
            f"parameters: the defaults, and the first value the log shows for {len(first)} "
            "of them (a change made before that is not known)",
        ),
    )
