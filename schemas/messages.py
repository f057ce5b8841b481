"""Every message DQPID puts on the wire, as frozen tagged msgspec Structs, and their codec.

Invariants (they keep old recordings and mixed-version peers working):
- The tag (field "type") of a message never changes; a breaking change gets a new Struct and tag.
- New fields get defaults, so a message from an older peer decodes with the current schema, and
  unknown fields are ignored, so a newer peer's message decodes here too.
- No numpy on the wire: sequences are tuples of float/int. Times are integer nanoseconds, with
  simulated time (`t_ns`) and wall-clock time (`wall_t_ns`, since the Unix epoch) kept apart.
- Non-finite numbers never pass `decode_message`: every float is `Finite`, and a rejected payload
  raises `MessageError` with a `reason` the receiver counts (never raised out of a callback).
- `SCHEMA_VERSION` goes into every recording's run metadata; bump it when a tag is added/retired.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal, TypeVar, get_args, overload

import msgspec
import numpy as np

from dqpid.core.observation import Hint as CoreHint
from dqpid.core.observation import StepObservation
from dqpid.core.observation import Transition as CoreTransition
from dqpid.errors import MessageError

SCHEMA_VERSION = 1

# --- limits (in the types, so decoding enforces them) ---------------------------------------
MAX_DOF = 8  # degrees of freedom per plant
MAX_GAINS = 3 * MAX_DOF  # (kp, ki, kd) per DOF
MAX_LEARNERS = MAX_DOF  # sub-learners of one agent (per_dof factoring: one per DOF)
MAX_TICKS_PER_STEP = 10_000
MAX_BATCH = 4096  # transitions in one insert or sample
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
MAX_TOML_CHARS = 1024 * 1024
# Safe in a key expression chunk. "(?!\n)": Python's "$" also matches before a final newline,
# which msgspec (re.search) would then accept; the lookahead is valid JSON Schema (ECMA) too.
ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$(?!\n)"

_FLOAT_MAX = 1.7976931348623157e308
Finite = Annotated[float, msgspec.Meta(ge=-_FLOAT_MAX, le=_FLOAT_MAX)]  # rejects NaN and +-inf
Id = Annotated[str, msgspec.Meta(pattern=ID_PATTERN)]
Count = Annotated[int, msgspec.Meta(ge=0)]
Seed = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]  # msgspec bounds must fit an int64
TimeNs = Annotated[int, msgspec.Meta(ge=0)]
Text = Annotated[str, msgspec.Meta(max_length=4096)]
PerDof = Annotated[tuple[Finite, ...], msgspec.Meta(max_length=MAX_DOF)]
Gains = Annotated[tuple[Finite, ...], msgspec.Meta(max_length=MAX_GAINS)]
PerLearner = Annotated[tuple[Finite, ...], msgspec.Meta(max_length=MAX_LEARNERS)]
IntPerLearner = Annotated[tuple[Count, ...], msgspec.Meta(max_length=MAX_LEARNERS)]
Probability = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
ReasonName = Annotated[str, msgspec.Meta(max_length=64)]  # a reject reason in a count map
ServiceState = Literal["starting", "ready", "running", "stopping", "stopped", "failed"]
Reason = Literal["malformed", "wrong_type", "non_finite", "oversized", "out_of_range"]
REASONS: tuple[str, ...] = get_args(Reason)


def wire_floats(a: Any) -> tuple[float, ...]:
    """An array or sequence as a flat tuple of Python floats (no numpy on the wire)."""
    return tuple(float(x) for x in np.asarray(a, dtype=np.float64).ravel())


def sim_time_ns(t_s: float) -> int:
    """Simulated seconds as the integer nanoseconds every message carries."""
    return round(float(t_s) * 1e9)


class _Wire(msgspec.Struct, frozen=True, kw_only=True, tag_field="type"):
    """Base of every top-level message: frozen, keyword-only, tagged by field "type"."""


class PlantState(_Wire, frozen=True, tag="PlantState"):
    """The plant after one control tick (10 Hz simulated in the default scenario)."""

    plant_id: Id
    tick: Count  # control tick since the start of the run
    t_ns: TimeNs  # simulated time
    wall_t_ns: TimeNs  # wall clock when published
    # Per-DOF fields: one value per tuned DOF, in the scenario's plant.dofs order (default
    # v_x m/s, w_z rad/s).
    ref: PerDof  # set point
    y_raw: PerDof  # measurement (e.g. velocimeter x, gyro z)
    y_filt: PerDof  # filtered measurement the PID and the learner see
    u: PerDof  # PID output after clamping
    x_m: Finite  # pose in the world frame
    y_m: Finite
    z_m: Finite
    yaw_rad: Finite
    gains: Gains  # gains in force (flat, per DOF)
    # Attitude (ZYX Euler angles with yaw_rad); None in recordings made before it was sent.
    roll_rad: Finite | None = None
    pitch_rad: Finite | None = None


class StepResult(_Wire, frozen=True, tag="StepResult"):
    """The learner-facing observation after one learning step (see core StepObservation)."""

    plant_id: Id
    step: Count  # learning step just run (0: the initial observation, no ticks)
    t_ns: TimeNs  # simulated time at the step's end
    y: PerDof
    ref: PerDof
    ref_step: PerDof
    e_start: PerDof
    e_ticks: Annotated[tuple[PerDof, ...], msgspec.Meta(max_length=MAX_TICKS_PER_STEP)] = ()
    wall_t_ns: TimeNs = 0
    # Step 0 of a run that starts with the relay autotune: the gains it found (the PID holds
    # them, the learner starts centred on them); t_ns is then the end of the autotune prefix.
    autotune_gains: Gains = ()

    @staticmethod
    def from_observation(
        obs: StepObservation, *, plant_id: str, step: int, t_ns: int, wall_t_ns: int = 0,
        autotune_gains: tuple[float, ...] = (),
    ) -> StepResult:
        return StepResult(
            plant_id=plant_id, step=step, t_ns=t_ns, wall_t_ns=wall_t_ns, y=wire_floats(obs.y),
            ref=wire_floats(obs.ref), ref_step=wire_floats(obs.ref_step),
            e_start=wire_floats(obs.e_start),
            e_ticks=tuple(wire_floats(row) for row in np.asarray(obs.e_ticks, float)),
            autotune_gains=autotune_gains,
        )

    def observation(self) -> StepObservation:
        """The core observation (arrays); e_ticks keeps shape (0, DOF) when there are no ticks."""
        ticks = np.array(self.e_ticks, float).reshape(len(self.e_ticks), len(self.y))
        return StepObservation(
            y=np.array(self.y, float), ref=np.array(self.ref, float),
            ref_step=np.array(self.ref_step, float), e_start=np.array(self.e_start, float),
            e_ticks=ticks,
        )


class GainCommand(_Wire, frozen=True, tag="GainCommand"):
    """Gains an agent asks a plant to apply; in lockstep mode it also asks for the next step."""

    agent_id: Id
    plant_id: Id  # the plant this command is addressed to
    step: Count  # learning step these gains are for
    gains: Gains
    t_ns: TimeNs  # simulated time of the observation the gains answer
    wall_t_ns: TimeNs = 0


class Refinement(msgspec.Struct, frozen=True, kw_only=True):
    """One refinement event: a sub-learner zoomed from `parent` into `child` (nested, untagged)."""

    learner: Count
    parent: Count
    child: Count
    depth: Count  # depth of the child
    centre: Gains  # gain centre of the child's grid


class NoHarm(msgspec.Struct, frozen=True, kw_only=True):
    """The no-harm guard of an agent (option `no_harm`; nested, untagged): per sub-learner."""

    reverts: IntPerLearner  # explored windows that cost more: back to the incumbent
    promotions: IntPerLearner  # explored gains that cost less became the incumbent
    restores: IntPerLearner  # promoted or detuned gains that measured worse were dropped again
    changes: IntPerLearner = ()  # plant changes seen (its cost jumped): gains backed off
    incumbent: Gains  # the incumbent gains, flat in the order of the gain vector


class AgentStatus(_Wire, frozen=True, tag="AgentStatus"):
    """What an agent did in one learning step; per-learner tuples have one entry per sub-learner."""

    agent_id: Id
    step: Count
    reward: PerLearner
    epsilon: Annotated[tuple[Probability, ...], msgspec.Meta(max_length=MAX_LEARNERS)]
    depth: IntPerLearner  # depth of the table the action was chosen in
    max_depth: IntPerLearner  # deepest table reached so far
    tables: IntPerLearner  # tables in the tree
    centroids: IntPerLearner  # centroids over all tables
    actions: IntPerLearner  # action index chosen
    gains: Gains
    refinements: Annotated[tuple[Refinement, ...], msgspec.Meta(max_length=MAX_LEARNERS)] = ()
    skipped_foreign: Count = 0  # foreign transitions this agent could not map (cumulative)
    no_harm: NoHarm | None = None  # the no-harm guard (None: option off)
    t_ns: TimeNs = 0
    wall_t_ns: TimeNs = 0


class Hint(msgspec.Struct, frozen=True, kw_only=True):
    """Wire form of core `Hint` (field for field; nested in a Transition, untagged)."""

    table: Count
    action: Count
    next_table: Count
    use_a: bool

    @staticmethod
    def from_core(hint: CoreHint) -> Hint:
        return Hint(table=int(hint.table), action=int(hint.action),
                    next_table=int(hint.next_table), use_a=bool(hint.use_a))

    def to_core(self) -> CoreHint:
        return CoreHint(self.table, self.action, self.next_table, self.use_a)


class Transition(_Wire, frozen=True, tag="Transition"):
    """Wire form of core `Transition` (field for field)."""

    source: Id
    seq: Count
    y: PerDof
    ref: PerDof
    gains: Gains
    reward: PerLearner
    y_next: PerDof
    ref_next: PerDof
    excited: Annotated[tuple[bool, ...], msgspec.Meta(max_length=MAX_DOF)]
    hints: Annotated[tuple[Hint, ...], msgspec.Meta(max_length=MAX_LEARNERS)] = ()

    @staticmethod
    def from_core(t: CoreTransition) -> Transition:
        def floats(v: tuple[float, ...]) -> tuple[float, ...]:
            return tuple(float(x) for x in v)  # numpy scalars are not wire values

        return Transition(
            source=t.source, seq=int(t.seq), y=floats(t.y), ref=floats(t.ref),
            gains=floats(t.gains), reward=floats(t.reward), y_next=floats(t.y_next),
            ref_next=floats(t.ref_next), excited=tuple(bool(e) for e in t.excited),
            hints=tuple(Hint.from_core(h) for h in t.hints),
        )

    def to_core(self) -> CoreTransition:
        return CoreTransition(
            source=self.source, seq=self.seq, y=self.y, ref=self.ref, gains=self.gains,
            reward=self.reward, y_next=self.y_next, ref_next=self.ref_next,
            excited=self.excited, hints=tuple(h.to_core() for h in self.hints),
        )


Batch = Annotated[tuple[Transition, ...], msgspec.Meta(max_length=MAX_BATCH)]


class SampleRequest(_Wire, frozen=True, tag="SampleRequest"):
    """A learner's one exchange with the replay service per learning step (query payload):
    store its new transitions, then draw a minibatch from the memory that holds them."""

    learner_id: Id
    n: Annotated[int, msgspec.Meta(ge=0, le=MAX_BATCH)]  # 0: store only, draw nothing
    seed: Seed  # seeds the service's draw for this request, so replays are reproducible
    scope: Literal["own", "all"] = "all"  # own: only this learner's transitions
    cer: bool = False  # combined experience replay: include the learner's newest transition
    # This learner's transitions to store before the draw, in seq order (each one's source is
    # `learner_id`); stored first, so the draw always sees the learner's newest transition.
    store: Batch = ()


class SampleReply(_Wire, frozen=True, tag="SampleReply"):
    """The replay service's answer to a SampleRequest."""

    learner_id: Id
    transitions: Batch
    stored: Count  # transitions the service held when it drew the sample


class EncodedSampleReply(_Wire, frozen=True, tag="SampleReply"):
    """A SampleReply put together from transitions that are already encoded (send side only).

    Encodes to exactly the bytes of the SampleReply with those transitions (same tag, fields
    and order), so receivers decode it as one. The replay service keeps what it stores in its
    wire form: a reply then copies 32 contiguous byte strings instead of walking 32 Transitions'
    scattered tuples and floats, which after an idle wait are cold in the cache.
    """

    learner_id: str
    transitions: tuple[msgspec.Raw, ...]
    stored: int


class ReplayStats(_Wire, frozen=True, tag="ReplayStats"):
    """Periodic state of the replay service."""

    stored: Count
    capacity: Count
    inserted: Count  # transitions accepted since start
    served: Count  # transitions sent in replies since start
    rejected: Count = 0  # messages rejected at the edge since start
    per_source: Annotated[dict[Id, Count], msgspec.Meta(max_length=256)] = {}
    wall_t_ns: TimeNs = 0
    recovered: Count = 0  # transitions read back from the data directory at start
    persisted: Count = 0  # transitions fsynced to the data directory (recovered included)
    rejected_by_reason: Annotated[dict[ReasonName, Count], msgspec.Meta(max_length=64)] = {}


class Heartbeat(_Wire, frozen=True, tag="Heartbeat"):
    """A service's periodic sign of life (dropping one is harmless; liveliness is the authority)."""

    service: Id
    id: Id
    seq: Count
    state: ServiceState = "running"
    wall_t_ns: TimeNs = 0
    pid: Count = 0  # the process that beats (0: not given), so a restarted service's is told apart


class Lifecycle(_Wire, frozen=True, tag="Lifecycle"):
    """A service changed state."""

    service: Id
    id: Id
    state: ServiceState
    detail: Text = ""
    wall_t_ns: TimeNs = 0
    # On "ready": the SHA-256 of the scenario the service runs (scenario.scenario_digest), so the
    # supervisor can tell a service started elsewhere with another scenario; "": none given.
    scenario_sha256: Text = ""
    # On "ready": the DQPID version the service runs ("": not given, e.g. an older one).
    version: Text = ""


# How an agent's Lifecycle details begin when it resumed ("ready") and once it re-synchronised
# after a restart ("running"); the supervisor and the report read them.
RESUMED_AT = "resumed at step "  # + the step of the checkpoint it resumed from
REJOINED_AT = "back at step "  # + the plant step it joined at, where from, learning lost


class RunControl(_Wire, frozen=True, tag="RunControl"):
    """Start or stop a run."""

    action: Literal["start", "stop"]
    run_id: Id
    detail: Text = ""
    wall_t_ns: TimeNs = 0


class RunMetadata(_Wire, frozen=True, tag="RunMetadata"):
    """What a run was: its scenario as given, seed, software versions, schema version."""

    run_id: Id
    scenario_toml: Annotated[str, msgspec.Meta(max_length=MAX_TOML_CHARS)]
    seed: Seed
    scenario_name: Text = ""
    versions: Annotated[dict[str, Text], msgspec.Meta(max_length=64)] = {}  # package -> version
    git_revision: Text = ""
    schema_version: Count = SCHEMA_VERSION
    wall_t_ns: TimeNs = 0


Message = (
    PlantState | StepResult | GainCommand | AgentStatus | Transition | SampleRequest | SampleReply
    | ReplayStats | Heartbeat | Lifecycle | RunControl | RunMetadata
)
MESSAGE_TYPES: tuple[type[Message], ...] = get_args(Message)
TYPES_BY_TAG: dict[str, type[Message]] = {str(t.__struct_config__.tag): t for t in MESSAGE_TYPES}

M = TypeVar("M", bound=msgspec.Struct)

# Stateless, so one of each serves every caller.
_MSGPACK_ENCODER = msgspec.msgpack.Encoder()
_MSGPACK_DECODER = msgspec.msgpack.Decoder(Message)
_JSON_ENCODER = msgspec.json.Encoder()


def tag_of(cls: type[Message]) -> str:
    """The never-changing tag of a message type (also its schema name after 'dqpid.')."""
    return str(cls.__struct_config__.tag)


def encode_message(msg: Message | EncodedSampleReply) -> bytes:
    """msgpack bytes of a message (validation happens at the receiving edge)."""
    return _MSGPACK_ENCODER.encode(msg)


Bytes = bytes | bytearray | memoryview


@overload
def decode_message(data: Bytes, expected: None = None) -> Message: ...
@overload
def decode_message(data: Bytes, expected: type[M]) -> M: ...
def decode_message(data: Bytes, expected: type[M] | None = None) -> M | Message:
    """Decode and validate one message; raise MessageError (with `reason`) if it is rejected.

    With `expected`, a valid message of another type is rejected as "wrong_type".
    """
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        msg = _MSGPACK_DECODER.decode(data)
    except msgspec.ValidationError as exc:
        raise MessageError(_reason_for(str(exc), data), str(exc)) from None
    except msgspec.DecodeError as exc:
        raise MessageError("malformed", str(exc)) from None
    if expected is not None and not isinstance(msg, expected):
        raise MessageError(
            "wrong_type", f"expected {expected.__name__}, got {type(msg).__name__}"
        )
    return msg


_RANGE = re.compile(r"Expected `(int|float)` [<>]=? |matching regex|Invalid enum value")


def _reason_for(error: str, data: Bytes) -> str:
    """Classify a msgspec ValidationError (only reached on the rejection path)."""
    try:
        raw = msgspec.msgpack.decode(data)
    except msgspec.DecodeError:
        # Typed decoding can fail validation before it reaches bytes that do not decode at
        # all (e.g. trailing garbage after a valid prefix): such a payload is malformed.
        return "malformed"
    if _has_non_finite(raw):
        return "non_finite"
    if "of length <=" in error:
        return "oversized"
    if _RANGE.search(error):
        return "out_of_range"
    return "malformed"


def _has_non_finite(obj: Any) -> bool:
    if isinstance(obj, float):
        return not math.isfinite(obj)
    if isinstance(obj, dict):
        return any(_has_non_finite(v) for v in obj.values())
    if isinstance(obj, list):
        return any(_has_non_finite(v) for v in obj)
    return False


def to_json_bytes(msg: msgspec.Struct) -> bytes:
    """JSON bytes of a message (the MCAP message encoding)."""
    return _JSON_ENCODER.encode(msg)


def json_schema_for(cls: type[msgspec.Struct]) -> dict[str, Any]:
    """JSON Schema whose root is the object schema of `cls` (nested types stay in $defs)."""
    schema = msgspec.json.schema(cls)
    defs: dict[str, Any] = dict(schema.get("$defs", {}))
    ref = schema.get("$ref")
    if ref is None:
        return schema
    root = dict(defs.pop(ref.rsplit("/", 1)[-1]))
    root["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    if defs:
        root["$defs"] = defs
    return root
