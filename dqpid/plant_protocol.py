"""The plant protocol, published: docs/plant-protocol.md and docs/schemas/<Tag>.json.

    python -m dqpid.plant_protocol docs        (make protocol; a test checks both are current)

Both are generated from the one topic table (`dqpid.topics`), the plant's row of the service
kinds (`dqpid.service_kinds.PLANT`) and the wire Structs (`dqpid.schemas.messages`, through the
same `json_schema_for` that gives the MCAP recording its schemas), so what a plant of one's own
is told cannot drift from what the run does. Only the per-mode rates and the sequence are
prose here; a plant topic without a per-mode rate fails the generation. What to install on a
robot comes from the checkout's constraints.txt (the versions the tests ran with).
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dqpid import topics
from dqpid.schemas.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    TYPES_BY_TAG,
    json_schema_for,
    tag_of,
)
from dqpid.schemas.scenario import Timing
from dqpid.service_kinds import PLANT
from dqpid.topics import TopicSpec

PAGE = "plant-protocol.md"
CONSTRAINTS = Path(__file__).resolve().parents[1] / "constraints.txt"
# What the example plant imports, as PyPI names (zenoh is eclipse-zenoh there).
ROBOT_PACKAGES = ("eclipse-zenoh", "msgspec", "numpy")
# StepResults of one layout, all wrong_shape and none fitting, that say the plant speaks
# another layout and end the run (the agent's LayoutWatch, services/agent/step_check.py, which
# asks again at once after each one, so they come in milliseconds).
LAYOUT_EVIDENCE = 3
SCHEMA_DIR = "schemas"  # beside the page: docs/schemas/<Tag>.json
_T = Timing()
# Rows every service has besides its own (keyed by kind and id).
EVERY_SERVICE = (topics.LIFECYCLE, topics.HEARTBEAT, topics.ALIVE)

# key -> (lockstep, realtime): how often the row's messages go, per run mode.
MODE_RATES: dict[str, tuple[str, str]] = {
    topics.PLANT_STATE.key: (
        "`ticks_per_step` of them per GainCommand, right after its StepResult",
        f"one per tick, every `control_dt_s / time_scale` wall seconds ({_T.control_dt_s:g} s "
        "with the default timing)"),
    topics.PLANT_STEP.key: (
        "step 0 once at `start`; step k + 1 once per GainCommand(step k); the newest one "
        "again for a command of another step",
        "step 0 at `start`, then one every `ticks_per_step` ticks whatever the agent does"),
    topics.AGENT_GAINS.key: (
        "one per StepResult(k) with k < steps: it asks for step k",
        "one per StepResult; the plant applies the newest valid one at its next tick"),
    topics.CONTROL.key: ("`start` once all services are ready, `stop` at the end",
                         "the same"),
    topics.LIFECYCLE.key: ("on change: starting, ready, running, stopped or failed",
                           "the same, plus a `running` note when a command gap starts or ends"),
    topics.HEARTBEAT.key: ("1 Hz wall, from the plant's loop", "the same"),
    topics.ALIVE.key: ("declared before `ready`, kept until the plant exits", "the same"),
}

SEQUENCE = f"""\
## Sequence

1. Open a Zenoh session to the run's hub endpoint (in the run folder: the `hub` of
   `credentials-<plant>.json`, the plant's role only, or of `credentials.json`, with the
   plant's user and password and the TLS CA, a path relative to the file, where the run has
   credentials; else `pids.json`'s `hub`; the run id is `pids.json`'s `run_id`). Multicast
   scouting off.
2. Declare the liveliness token `alive/plant/<plant>`, subscribe to `control` and to
   `agent/<agent>/gains` (agent *i* drives plant *i*), publish Lifecycle `starting`, then
   `ready` with `scenario_sha256` = the SHA-256 of the run folder's `scenario.toml` (the
   supervisor refuses a plant that runs another scenario; `""` skips the check). The
   supervisor waits `services.startup_timeout_s` for it.
3. On RunControl `start`: reset and publish StepResult(step 0), the initial observation (no
   ticks, `e_ticks = []`), and Lifecycle `running`. A StepResult whose per-DOF vectors (`y`,
   `ref`, `ref_step`, `e_start`, each row of `e_ticks`) do not have one value per tuned DOF is
   rejected as `wrong_shape`. One among valid ones is only counted (a corrupted or forged
   message cannot end a run); but when the plant's first {LAYOUT_EVIDENCE} StepResults all
   have one such layout and none fitted (in lockstep the agent asks again at once after
   each), the plant speaks another layout than the scenario: the agent stops the run, and
   `dqpid run` fails in one line such as `plant0 sends per-DOF vectors of 2 values
   (StepResult y, ref, ref_step, e_start); this scenario tunes 1 DOF (plant.dofs =
   ["v_x"])`.
4. **Lockstep** (`mode = "lockstep"`): on GainCommand(step k) from its agent, addressed to this
   plant, with k the plant's current step and k < `steps`, run `ticks_per_step` control ticks
   with those gains, publish StepResult(step k + 1), then one PlantState per tick. Gains of
   the wrong length, non-finite, negative or above `agent.gain_max` are counted and never
   applied: the step runs with the gains in force. A command for another step is counted and
   answered with the newest StepResult again (how a restarted agent re-synchronises).
5. **Realtime** (`mode = "realtime"`): after `start` tick on your own clock, apply the newest
   valid command at the next tick, publish a StepResult every `ticks_per_step` ticks. After a
   few steps without a command hold `safe_gains` (or the last good gains).
6. On RunControl `stop`: publish Lifecycle `stopped` whose detail is the JSON
   `{{"exit_code": 0, "rejected": {{reason: n}}, "counters": {{name: n}}}}` (the summary shows
   it) and close the session. The stop's `detail` is `""` for a run that completed, else the
   one line why it failed or was stopped (the example prints it and exits 1; 130 or 143 when
   SIGINT or SIGTERM stopped it first, 0 only for a completed run).

Per tick, as DQPID's own plants do: error = ref − filtered measurement, PID (velocity form,
output clamped to `timing.u_max`), apply, measure, filter (`y ← (1 − α)·y + α·measurement`,
α = `timing.filter_alpha`). A StepResult carries `y` (filtered, at the step's end), `ref` (set
point of the next step's first tick), `ref_step` (set point of this step's first tick),
`e_start` (error at its first tick) and `e_ticks` (ref − filtered, per tick). Every per-DOF
vector has one value per tuned DOF, in the order of the scenario's `plant.dofs` (default
`["v_x", "w_z"]`). Gains are flat per DOF: `[kp_0, ki_0, kp_1, ki_1]` for two DOFs
(`agent.gain_form = "pi"`; "pid" adds kd after each ki).
With `agent.gain_param = "ti"` a DOF's second gain is the integral time Ti (> 0; refuse 0) and
the PI is the authors' Δu = Kp·(e_k − e_{{k−1}}) + (Kp·T/Ti)·e_{{k−1}}.
Times are integer nanoseconds: `t_ns` simulated since `start`, `wall_t_ns` since the epoch.
Every float must be finite: a message with NaN or infinity is rejected whole and counted.
Payloads are msgpack (the schemas below describe the same structure); the field `type` is the
message's tag. Schema version {SCHEMA_VERSION}.
"""


def robot_pins(path: Path = CONSTRAINTS) -> dict[str, str]:
    """The pinned version of each of ROBOT_PACKAGES in `path` (constraints.txt); KeyError
    naming those it does not pin."""
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", path.read_text(encoding="utf-8"),
                           flags=re.MULTILINE))
    missing = [name for name in ROBOT_PACKAGES if name not in pins]
    if missing:
        raise KeyError(f"{path} pins no version of {missing}")
    return {name: pins[name] for name in ROBOT_PACKAGES}


def robot_section() -> list[str]:
    """What a plant's own machine needs: Python and the example's three packages, pinned."""
    pins = robot_pins()
    return [
        "## On the robot", "",
        "The example needs Python 3.11 or newer (for `tomllib`) and three packages, at the "
        "versions DQPID is tested with (its `constraints.txt`; zenoh's PyPI name is "
        "`eclipse-zenoh`):", "",
        "```", "pip install " + " ".join(f"{n}=={v}" for n, v in pins.items()), "```", "",
        "Copy `examples/first_order_plant.py` and `docs/schemas/` (give `--schemas DIR` when "
        "they are not `../docs/schemas` beside it), and per run the run folder's "
        "`scenario.toml`, `credentials-<plant>.json` and `tls/ca.pem`.", "",
    ]


def escape_html(text: str) -> str:
    """`text` with `<` and `>` escaped outside its code spans (inside one a backslash would
    show), so that Markdown takes `<run>` for text, not for an HTML tag."""
    parts = text.split("`")
    return "`".join(p if i % 2 else p.replace("<", "\\<").replace(">", "\\>")
                    for i, p in enumerate(parts))


def table_row(cells: Sequence[str]) -> str:
    """One Markdown table row of `cells`, each escaped outside its code spans."""
    return "| " + " | ".join(escape_html(c) for c in cells) + " |"


def plant_rows() -> tuple[tuple[TopicSpec, str], ...]:
    """(row, "publishes" | "takes") of every topic a plant speaks, in table order."""
    out: list[tuple[TopicSpec, str]] = []
    for spec in topics.TOPICS:
        if spec in PLANT.publishes or spec in EVERY_SERVICE:
            out.append((spec, "publishes"))
        elif spec in PLANT.subscribes:
            out.append((spec, "takes"))
    return tuple(out)


def message_tags(rows: Sequence[tuple[TopicSpec, str]]) -> list[str]:
    """The message tags the rows carry (those with a wire Struct), in order."""
    tags = [t for spec, _ in rows for t in spec.payload.split("/")]
    return list(dict.fromkeys(t for t in tags if t in TYPES_BY_TAG))


def _type_text(prop: dict[str, Any]) -> str:
    """A property's JSON Schema as a short text: type and limits."""
    if "anyOf" in prop:
        return " or ".join(_type_text(p) for p in prop["anyOf"])
    if "enum" in prop:
        return " \\| ".join(json.dumps(v) for v in prop["enum"])
    if "const" in prop:
        return json.dumps(prop["const"])
    if "$ref" in prop:
        return prop["$ref"].rsplit("/", 1)[-1]
    kind = prop.get("type", "any")
    limits = []
    if kind == "array":
        kind = f"array of {_type_text(prop.get('items', {}))}"
        if "maxItems" in prop:
            limits.append(f"≤ {prop['maxItems']} items")
    if kind == "object" and "additionalProperties" in prop:
        kind = f"object of {_type_text(prop['additionalProperties'])}"
    if "minimum" in prop and "maximum" in prop and prop["minimum"] == -prop["maximum"]:
        limits.append("finite")
    else:
        limits += [f"≥ {prop['minimum']}" for _ in [0] if "minimum" in prop]
        limits += [f"≤ {prop['maximum']}" for _ in [0] if "maximum" in prop]
    if "pattern" in prop:
        limits.append("an id (`[A-Za-z0-9][A-Za-z0-9_.-]{0,63}`)")
    if "maxLength" in prop:
        limits.append(f"≤ {prop['maxLength']} chars")
    return kind + (f" ({', '.join(limits)})" if limits else "")


def fields_table(tag: str) -> list[str]:
    schema = json_schema_for(TYPES_BY_TAG[tag])
    required = set(schema.get("required", ()))
    lines = [f"### {tag}", "", str(schema.get("description", "")).split("\n")[0], "",
             "| field | type | required |", "|---|---|---|"]
    for name, prop in schema["properties"].items():
        default = "" if name in required else f"no (default {json.dumps(prop.get('default'))})"
        lines.append(table_row((f"`{name}`", _type_text(prop),
                                "yes" if name in required else default)))
    return [*lines, "", f"JSON Schema: [{SCHEMA_DIR}/{tag}.json]({SCHEMA_DIR}/{tag}.json)", ""]


def page() -> str:
    rows = plant_rows()
    missing = [spec.key for spec, _ in rows if spec.key not in MODE_RATES]
    if missing:
        raise KeyError(f"no per-mode rate for plant topic(s) {missing}: add them to MODE_RATES")
    lines = [
        "# The plant protocol", "",
        "<!-- Generated by `make protocol` (python -m dqpid.plant_protocol docs) from "
        "dqpid/topics.py, dqpid/service_kinds.py and schemas/messages.py; do not edit. -->", "",
        "What a plant of one's own (a robot, another simulator) publishes and takes to join a "
        "`dqpid run` whose scenario says `[plant] kind = \"external\"`. The run starts every "
        "other service and waits for the plant; `examples/first_order_plant.py` is a complete "
        "plant that imports nothing of DQPID (only zenoh, msgspec and numpy):", "",
        "```", "dqpid run scenarios/first-order.toml --out runs/first-order",
        "python examples/first_order_plant.py --run-dir runs/first-order   # another terminal",
        "```", "",
        "## Topics", "",
        "Keys are under `dqpid/<run>/`; `<plant>` is the plant's id (`plant0`), `<agent>` its "
        "agent's (`agent0`), `<service>` is `plant` and `<id>` the plant's id.", "",
        table_row(("the plant", "key under dqpid/<run>/", "payload", "QoS", "lockstep",
                   "realtime")),
        "|---|---|---|---|---|---|",
    ]
    for spec, role in rows:
        lock, real = MODE_RATES[spec.key]
        key = spec.key.removeprefix(topics.PREFIX)
        lines.append(table_row((role, f"`{key}`", spec.payload, spec.qos(), lock, real)))
    lines += ["", "QoS: reliable with CongestionControl.BLOCK for everything that must arrive "
              "(Zenoh's default DROP lost 35-46 % of a fast stream here); heartbeats are "
              "best-effort DROP; the liveliness token, not the heartbeat, says the plant is "
              "there.", "", SEQUENCE, *robot_section(), "## Messages", ""]
    for tag in message_tags(rows):
        lines += fields_table(tag)
    return "\n".join(lines).rstrip() + "\n"


def schema_files() -> dict[str, str]:
    """docs/schemas/<Tag>.json of every wire message: file name -> text."""
    return {f"{tag_of(cls)}.json": json.dumps(json_schema_for(cls), indent=2, sort_keys=True)
            + "\n" for cls in MESSAGE_TYPES}


def write(docs: Path) -> list[Path]:
    """Write the page and the schema files under `docs`; the paths written."""
    (docs / SCHEMA_DIR).mkdir(parents=True, exist_ok=True)
    paths = [docs / PAGE]
    paths[0].write_text(page(), encoding="utf-8")
    for name, text in schema_files().items():
        path = docs / SCHEMA_DIR / name
        path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    for path in write(Path(args[0]) if args else Path("docs")):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
