"""Configuration of ``qdgset generate``: a TOML or YAML file, or the built-in default job.

Schema (every key optional; unknown keys are refused with the list of known ones)::

    seed = 0                      # master seed; per-object seeds derive from (seed, object name)
    protocol = "qdg-shake"        # trial protocol (qdgset.sim.protocol; a bare name = its latest version, stored as NAME@VERSION)
    gripper = "panda"             # panda, wsg50, xarm, a spec file or a hand YAML relative to the config
                                  # (docs/grippers.md; a hand runs qdg-hand@2 for any qdg-shake protocol,
                                  # and needs [augmentation] count = 0 and no prior)
    method = "approach-robust"    # search method for core objects (default: qdgset.search.DEFAULT_METHOD)
    budget = 5000                 # simulated trials per core object (DR re-trials included)
    dr_trials = 3                 # re-trials per success; robust = held in all of them (paper: k = 3)
    quality_trials = 0            # >0: every success-archive elite re-tried that many times at the end,
                                  # quality = fraction held (e.g. 10); 0: quality = fraction of the
                                  # dr_trials re-trials (NaN where the search ran none)
    batch_size = 500              # offspring per generation
    limit = 0                     # most core objects over all sources (0 = no limit)
    masses = "masses.json"        # {name: kg} table or a JSON file (relative to the config file)
    density = 400.0               # kg/m³ for objects without a mass
    friction = 1.0                # object friction coefficient
    keep = "archive+negatives"    # grasp-file rows: archive | archive+negatives | all
    report = false                # build the report at the end (the default job always tries)
    prior = "model.qdgm"          # optional: a grasp model (qdgset train) picks every core object's
                                  # first generation among prior_candidates scored genomes
                                  # (docs/learning.md, "Learned bootstrap"); relative to the config file
    prior_candidates = 20000      # genomes the prior scores per core object (no simulation)
    prior_filter = 4              # with a prior, the model also picks the best quarter of 4x the
                                  # emitters' offspring each generation (0 = off; docs/learning.md)

    [augmentation]
    count = 2                     # K augmented copies per core object
    range = [0.5, 1.5]            # each scale factor ai ~ U[lo, hi]

    [transfer]                    # how an augmentation is bootstrapped from its core (docs/method.md, "Grasp transfer")
    variant = "default"           # qdgset.pipeline.bootstrap: "default" = DEFAULT_VARIANT, the one
                                  # `qdgset bench transfer` measured best: the core's successes ranked by
                                  # its labels and transferred until one more costs more than the core's
                                  # search paid per robust grasp, pads re-centred, depth re-fitted, poses
                                  # the collision query rejects not simulated, then the default search
                                  # until the budget; "paper" = QDGset's (the whole success archive, pad
                                  # centres moved with D, evaluated once, stopped)
    budget = "auto"               # simulated trials per augmentation, the transfer included, for a
                                  # variant that searches on (+search); "auto": the core budget
    threshold = "auto"            # a transfer succeeds when at least this many grasps carry over;
                                  # "auto": 500 (the paper's) scaled by budget / 5000, at least 1
    continue_budget = 0           # a variant that stops (no +search): this many search trials after
                                  # the transfer instead (0 = stop, as the paper); given without a
                                  # variant, the variant is "paper" (the setting's meaning before variants)

    [limits]
    object_timeout_s = 0          # >0: an object still running after this many seconds is stopped
                                  # (its worker killed where needed) and recorded as failed

    [observations]                # camera views of every done object (docs/observations.md); absent: none
    views = 8                     # views per object (the default job renders 8)
    width = 640                   # image size (pixels) and horizontal field of view (degrees),
    height = 480                  # or intrinsics = [fx, fy, cx, cy]
    fov = 60
    fill = 0.6                    # share of the image's smaller side the object spans (or distance = [lo, hi] m)
    hemisphere = false            # cameras on the upper hemisphere (z >= 0 of the mesh frame) only
    noise = "none"                # none, kinect or "kinect:sigma0=0.002,..."
    points = 0                    # >0: a fixed-size subsample of each view's points too
    sampler = "fps"               # fps (farthest point) or voxel

    [[sources]]                   # one table per source, in order
    kind = "ycb"                  # ycb, kit, 3dnet, egad, shapenetcore, shapenetsem, graspnet, folder, builtin
    root = "/data/ycb"            # relative paths are relative to the config file
    options = { variant = "google_16k" }
    masses = "objects.json"       # optional, this source only
    limit = 10                    # optional, this source only
    rescale = { reference = "sizes.json", measure = "diagonal" }
                                  # optional: scale each object so that the source's size distribution
                                  # matches the reference's (quantile mapping, one isotropic factor per
                                  # object, stored in the catalog); reference = a JSON file of sizes
                                  # in metres ({name: m} or [m, ...]), a list of sizes, or
                                  # "source:N" (the sizes of source N of this config, e.g. YCB)
    gripper = "wsg50"             # optional: this source's gripper (a dataset may mix grippers)

The same keys in YAML. Settings that change results (seed, protocol, gripper, method, budget, dr_trials,
quality_trials, batch_size, keep, density, friction, augmentation, transfer, rescaling, observations, prior) are stored
in the dataset's catalog; a later run on the same dataset must use the same ones (sources and
limits may grow).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from qdgset.errors import ConfigError
from qdgset.grippers.hand import canonical_any_gripper, load_any_gripper
from qdgset.grippers.load import load_gripper
from qdgset.objects.rescale import MEASURES
from qdgset.objects.sources import ALIASES, SOURCES
from qdgset.observe.views import ViewSettings
from qdgset.pipeline.bootstrap import DEFAULT_VARIANT, PAPER_VARIANT, parse_variant, variant_name
from qdgset.pipeline.searching import check_method
from qdgset.search.methods import DEFAULT_METHOD, get_method
from qdgset.sim.engines import engine_protocol_id, names_hand
from qdgset.sim.protocol import DEFAULT_PROTOCOL

DEFAULT_BUDGET = 5000
#: ``prior_filter`` when none is given: qdgset.search.prior.PRIOR_FILTER_FACTOR (not imported here:
#: scikit-learn loads only for a job with a prior; a test keeps the two equal).
DEFAULT_PRIOR_FILTER = 4
#: ``[transfer] variant`` when none is given (canonical name of qdgset.pipeline.bootstrap.DEFAULT_VARIANT).
DEFAULT_TRANSFER_VARIANT = variant_name(DEFAULT_VARIANT)

#: The built-in default job (``qdgset generate --out DIR`` with no config): the four objects of
#: :data:`qdgset.objects.builtin.DEFAULT_SET`, K augmentations each. This is the one place to retune
#: it when the trial physics gets slower or faster: the README's figures come from
#: ``/usr/bin/time -v qdgset generate --out DIR`` (targets: at most 5 min wall and 4 min of CPU on
#: an idle 2-vCPU machine, at least 300 robust grasps).
DEFAULT_JOB = {
    "budget": 2000,  # simulated trials per core object, re-trials included
    "augmentations": 2,  # K per core object
    "observations": {"views": 8},  # camera views of every object (640x480, docs/observations.md)
}
DEFAULT_JOB_AUGMENTATIONS = DEFAULT_JOB["augmentations"]

#: The paper's transfer criterion (500 grasps carried over) and the budget it is scaled from:
#: ``threshold = "auto"`` gives ``round(500 * budget / 5000)``, so that the criterion asks the same
#: share of a smaller search.
PAPER_TRANSFER_THRESHOLD = 500
TRANSFER_REFERENCE_BUDGET = DEFAULT_BUDGET


def auto_transfer_threshold(budget: int) -> int:
    """The transfer threshold for a core budget: 500 at 5000 trials, in proportion, at least 1."""
    return max(1, int(round(PAPER_TRANSFER_THRESHOLD * int(budget) / TRANSFER_REFERENCE_BUDGET)))

KEEP_CHOICES = ("archive", "archive+negatives", "all")


@dataclass(frozen=True)
class SourceSpec:
    """One object source: ``kind`` (see qdgset.objects.sources), ``root``, adapter ``options``."""

    kind: str
    root: str | None = None
    options: dict = field(default_factory=dict)
    masses: Any = None
    limit: int | None = None
    rescale: dict | None = None  # {"reference": path | [sizes] | "source:N", "measure": ...}
    gripper: str | None = None  # this source's gripper (default: the config's), docs/grippers.md


@dataclass(frozen=True)
class GenerateConfig:
    """Everything a generation run needs besides the output folder and the executor."""

    sources: tuple[SourceSpec, ...] = (SourceSpec("builtin", options={"names": "default"}),)
    seed: int = 0
    protocol: str = DEFAULT_PROTOCOL
    gripper: str = "panda"  # a built-in name or a spec file's absolute path (docs/grippers.md)
    method: str = DEFAULT_METHOD
    budget: int = DEFAULT_BUDGET
    dr_trials: int = 3
    quality_trials: int = 0
    batch_size: int = 500
    limit: int = 0
    masses: Any = None
    density: float | None = None
    friction: float = 1.0
    keep: str = "archive+negatives"
    augmentations: int = DEFAULT_JOB_AUGMENTATIONS
    augmentation_range: tuple[float, float] = (0.5, 1.5)
    transfer_threshold: int | None = None  # None: auto_transfer_threshold(budget)
    transfer_variant: str = DEFAULT_TRANSFER_VARIANT  # canonical name (qdgset.pipeline.bootstrap.parse_variant)
    transfer_budget: int | None = None  # trials per augmentation for a +search variant; None: the core budget
    continue_budget: int = 0
    object_timeout_s: float = 0.0
    observations: dict | None = None  # [observations]: qdgset.observe.views.ViewSettings fields; None: no views
    prior: str | None = None  # a grasp model file's absolute path: the learned bootstrap of core objects
    prior_sha256: str | None = None  # the model file's content, read once when the config is parsed
    prior_candidates: int = 20_000
    prior_filter: int = DEFAULT_PRIOR_FILTER  # with a prior: offspring asked per one simulated (0: no filter)
    report: bool = False
    path: str | None = None  # the config file, where there is one
    is_default: bool = False

    def with_seed(self, seed: int | None) -> "GenerateConfig":
        return self if seed is None else replace(self, seed=_int(seed, "seed", lo=0))

    @property
    def augmentation_budget(self) -> int:
        """An augmentation's trials: its whole budget for a variant that searches on (``transfer.budget``,
        else the core budget), else the trials searched on after the transfer (``continue_budget``)."""
        if parse_variant(self.transfer_variant).search:
            return int(self.budget if self.transfer_budget is None else self.transfer_budget)
        return int(self.continue_budget)

    @property
    def threshold(self) -> int:
        """The transfer threshold in grasps (the configured one, else scaled from the budget)."""
        return auto_transfer_threshold(self.budget) if self.transfer_threshold is None else int(self.transfer_threshold)

    def result_settings(self) -> dict:
        """The settings that change results: stored in the catalog, compared on resume.

        The protocol is stored as ``NAME@VERSION``: a bare name means the latest version, so a
        dataset begun under an older version must not silently resume under a newer one.
        """
        out = {
            "seed": self.seed,
            "protocol": engine_protocol_id(self.protocol, self.gripper),
            "method": self.method,
            "budget": self.budget,
            "dr_trials": self.dr_trials,
            "batch_size": self.batch_size,
            "keep": self.keep,
            "density": self.density,
            "friction": self.friction,
            "augmentations": self.augmentations,
            "augmentation_range": list(self.augmentation_range),
            "transfer_threshold": self.threshold,
            "continue_budget": self.continue_budget,
        }
        if self.transfer_variant != PAPER_VARIANT:  # datasets of the paper's transfer (older ones) resume unchanged
            out["transfer_variant"] = self.transfer_variant
            out["transfer_budget"] = self.augmentation_budget
        # only where used, so that datasets made before these settings existed resume unchanged
        if self.gripper != "panda":
            g = load_any_gripper(self.gripper)
            out["gripper"] = f"{g.name}@{g.digest}"  # an edited spec file must not resume silently
        # keyed by what the source is, not its position, so that sources may be added later
        per_source = {json.dumps([s.kind, s.root, s.options], sort_keys=True, default=str): load_any_gripper(s.gripper)
                      for s in self.sources if s.gripper}
        if per_source:
            out["source_grippers"] = {k: f"{g.name}@{g.digest}" for k, g in per_source.items()}
        if self.quality_trials:
            out["quality_trials"] = self.quality_trials
        if self.observations:
            out["observations"] = self.view_settings().to_dict()
        if self.prior:  # by content: a retrained model must not resume silently
            out["prior"] = {"sha256": self.prior_sha256, "candidates": self.prior_candidates}
            if self.prior_filter:
                out["prior"]["filter"] = self.prior_filter
        rescaled = {str(i): s.rescale for i, s in enumerate(self.sources) if s.rescale}
        if rescaled:
            out["rescale"] = rescaled
        return out

    def view_settings(self) -> ViewSettings | None:
        """The camera views to render for every object (None: none); the job's seed unless one is given."""
        if not self.observations:
            return None
        return ViewSettings.from_dict({"seed": self.seed, **self.observations})

    def settings_hash(self) -> str:
        text = json.dumps(self.result_settings(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["sources"] = [asdict(s) for s in self.sources]
        d["augmentation_range"] = list(self.augmentation_range)
        return json.loads(json.dumps(d, default=str))


def default_config() -> GenerateConfig:
    """The built-in default job: DEFAULT_SET (3 convex shapes + the pybullet mug), K = 2."""
    return GenerateConfig(budget=DEFAULT_JOB["budget"], augmentations=DEFAULT_JOB["augmentations"], report=True,
                          observations=dict(DEFAULT_JOB["observations"]), is_default=True)


# --------------------------------------------------------------------------------------------
# parsing

_TOP_KEYS = {
    "seed", "protocol", "gripper", "method", "budget", "dr_trials", "quality_trials", "batch_size", "limit", "masses", "density",
    "friction", "keep", "report", "augmentation", "transfer", "limits", "sources", "observations",
    "prior", "prior_candidates", "prior_filter",
}
_AUG_KEYS = {"count", "range"}
_TRANSFER_KEYS = {"variant", "budget", "threshold", "continue_budget"}
_SOURCE_KEYS = {"kind", "root", "options", "masses", "limit", "rescale", "gripper"}
_LIMIT_KEYS = {"object_timeout_s"}
_OBSERVATION_KEYS = {"views", "width", "height", "fov", "intrinsics", "distance", "fill", "hemisphere", "seed", "noise",
                     "points", "sampler", "voxel"}
_RESCALE_KEYS = {"reference", "measure"}


def _gripper(value: Any, base: Path, where: str) -> str:
    """A gripper setting: a built-in name, or a spec file (resolved against the config's folder)."""
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where} must be a built-in name (panda, wsg50, xarm) or a spec file, got {value!r}")
    if value.lower().endswith((".yaml", ".yml")):
        value = str((base / os.path.expanduser(value)).resolve())
    try:  # one spelling per gripper in the catalog and the settings hash (aliases resolved)
        return canonical_any_gripper(value)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def load_config(path: str | os.PathLike) -> GenerateConfig:
    """Read a TOML (``.toml``) or YAML (``.yaml``/``.yml``) config file; ConfigError on any problem."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such config file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read the config file ({exc})") from exc
    ext = p.suffix.lower()
    if ext == ".toml":
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from exc
    elif ext in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ConfigError(f"{p}: not valid YAML{where} ({problem})") from exc
        if data is None:
            data = {}
    else:
        raise ConfigError(f"{p}: config files must be TOML (.toml) or YAML (.yaml, .yml), not {ext or 'no extension'!r}")
    return parse_config(data, base_dir=p.resolve().parent, name=str(p))


def parse_config(data: Any, *, base_dir: str | os.PathLike | None = None, name: str = "config") -> GenerateConfig:
    """Validate a config mapping (the parsed file) into a :class:`GenerateConfig`."""
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: the config must be a table of settings, not {type(data).__name__}")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    _unknown(data, _TOP_KEYS, name)
    d = GenerateConfig()
    kw: dict[str, Any] = {}
    if "seed" in data:
        kw["seed"] = _int(data["seed"], f"{name}: seed", lo=0)
    for key in ("protocol", "method", "keep"):
        if key in data:
            if not isinstance(data[key], str) or not data[key]:
                raise ConfigError(f"{name}: {key} must be a non-empty string, got {data[key]!r}")
            kw[key] = data[key]
    if "gripper" in data:
        kw["gripper"] = _gripper(data["gripper"], base, f"{name}: gripper")
    if "budget" in data:
        kw["budget"] = _int(data["budget"], f"{name}: budget", lo=1)
    if "dr_trials" in data:
        kw["dr_trials"] = _int(data["dr_trials"], f"{name}: dr_trials", lo=0)
    if "quality_trials" in data:
        kw["quality_trials"] = _int(data["quality_trials"], f"{name}: quality_trials", lo=0)
    if "batch_size" in data:
        kw["batch_size"] = _int(data["batch_size"], f"{name}: batch_size", lo=1)
    if "limit" in data:
        kw["limit"] = _int(data["limit"], f"{name}: limit", lo=0)
    if "masses" in data:
        kw["masses"] = _masses(data["masses"], base, f"{name}: masses")
    if "density" in data:
        kw["density"] = _float(data["density"], f"{name}: density", positive=True)
    if "friction" in data:
        kw["friction"] = _float(data["friction"], f"{name}: friction", positive=False)
    if "report" in data:
        if not isinstance(data["report"], bool):
            raise ConfigError(f"{name}: report must be true or false, got {data['report']!r}")
        kw["report"] = data["report"]
    if "augmentation" in data:
        aug = data["augmentation"]
        if isinstance(aug, int) and not isinstance(aug, bool):
            aug = {"count": aug}
        if not isinstance(aug, dict):
            raise ConfigError(f"{name}: augmentation must be a table (count, range), got {aug!r}")
        _unknown(aug, _AUG_KEYS, f"{name}: augmentation")
        if "count" in aug:
            kw["augmentations"] = _int(aug["count"], f"{name}: augmentation.count", lo=0)
        if "range" in aug:
            r = aug["range"]
            if not (isinstance(r, (list, tuple)) and len(r) == 2):
                raise ConfigError(f"{name}: augmentation.range must be [lo, hi], got {r!r}")
            lo = _float(r[0], f"{name}: augmentation.range[0]", positive=True)
            hi = _float(r[1], f"{name}: augmentation.range[1]", positive=True)
            if lo > hi:
                raise ConfigError(f"{name}: augmentation.range must satisfy 0 < lo <= hi, got [{lo}, {hi}]")
            kw["augmentation_range"] = (lo, hi)
    if "transfer" in data:
        tr = data["transfer"]
        if not isinstance(tr, dict):
            raise ConfigError(f"{name}: transfer must be a table (variant, budget, threshold, continue_budget), got {tr!r}")
        _unknown(tr, _TRANSFER_KEYS, f"{name}: transfer")
        if "threshold" in tr and tr["threshold"] != "auto":
            kw["transfer_threshold"] = _int(tr["threshold"], f"{name}: transfer.threshold", lo=0)
        if "continue_budget" in tr:
            kw["continue_budget"] = _int(tr["continue_budget"], f"{name}: transfer.continue_budget", lo=0)
        kw.update(_transfer_variant(tr, name))
    if "limits" in data:
        lim = data["limits"]
        if not isinstance(lim, dict):
            raise ConfigError(f"{name}: limits must be a table (object_timeout_s), got {lim!r}")
        _unknown(lim, _LIMIT_KEYS, f"{name}: limits")
        if "object_timeout_s" in lim:
            kw["object_timeout_s"] = _float(lim["object_timeout_s"], f"{name}: limits.object_timeout_s", positive=False)
    if "observations" in data:
        kw["observations"] = _observations(data["observations"], name)
    kw.update(_prior(data, base, name))
    if "sources" in data:
        kw["sources"] = _sources(data["sources"], base, name)
    cfg = replace(d, **kw, path=name)
    validate(cfg, name)
    return cfg


def _observations(obs: Any, name: str) -> dict:
    """The ``[observations]`` table (checked in full by :func:`validate`, through ViewSettings)."""
    if not isinstance(obs, dict):
        raise ConfigError(f"{name}: observations must be a table (views, width, height, fov, ...), got {obs!r}")
    _unknown(obs, _OBSERVATION_KEYS, f"{name}: observations")
    return dict(obs)


def _transfer_variant(tr: dict, name: str) -> dict:
    """``transfer.variant`` (checked, canonical name) and ``transfer.budget`` ("auto" or trials);
    ``continue_budget`` belongs to a variant that stops, ``budget`` to one that searches on. A config
    that gives ``continue_budget`` and no variant means the paper's transfer (what it meant before
    variants existed)."""
    kw: dict[str, Any] = {}
    if "variant" in tr:
        if not isinstance(tr["variant"], str):
            raise ConfigError(f"{name}: transfer.variant must be a variant name (e.g. \"default\", \"paper\"), got {tr['variant']!r}")
        try:
            kw["transfer_variant"] = variant_name(tr["variant"])
        except ConfigError as exc:
            raise ConfigError(f"{name}: {exc}") from exc
    if "variant" not in tr and int(tr.get("continue_budget", 0) or 0) > 0:
        kw["transfer_variant"] = PAPER_VARIANT  # what continue_budget meant before variants existed
    v = parse_variant(kw.get("transfer_variant", DEFAULT_TRANSFER_VARIANT))
    if "budget" in tr and tr["budget"] != "auto":
        kw["transfer_budget"] = _int(tr["budget"], f"{name}: transfer.budget", lo=1)
        if not v.search:
            raise ConfigError(f"{name}: transfer.budget is for a variant that searches on (+search), not {v.name!r}; "
                              "use transfer.continue_budget")
    if v.search and int(tr.get("continue_budget", 0) or 0) > 0:
        raise ConfigError(f"{name}: transfer.continue_budget is for a variant that stops; {v.name!r} searches on "
                          "until transfer.budget")
    return kw


def validate(cfg: GenerateConfig, name: str = "config") -> None:
    """Check names that need other layers (protocol, method, keep, source kinds)."""

    grippers = [("gripper", cfg.gripper)] + [(f"sources[{i}]: gripper", s.gripper) for i, s in enumerate(cfg.sources) if s.gripper]
    for where, g in grippers:  # the protocol each gripper's engine runs (a hand's: qdg-hand)
        try:
            engine_protocol_id(cfg.protocol, g)
        except (ConfigError, ValueError) as exc:
            raise ConfigError(f"{name}: protocol: {exc}" + ("" if where == "gripper" else f" ({where})")) from exc
    try:
        cfg.view_settings()
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(f"{name}: observations: {exc}") from exc
    try:
        check_method(cfg.method)
    except ConfigError as exc:
        raise ConfigError(f"{name}: method: {exc}") from exc

    for where, g in grippers:
        try:
            load_any_gripper(g)
        except ConfigError as exc:
            raise ConfigError(f"{name}: {where}: {exc}") from exc
    hands = [where for where, g in grippers if names_hand(g)]
    if hands and cfg.augmentations:  # the transfer maps parallel-jaw grasps (a hand's synergy would not follow)
        raise ConfigError(f"{name}: {hands[0]} is a hand: augmentations transfer parallel-jaw grasps only (so far); "
                          "set [augmentation] count = 0")
    if hands and cfg.prior:
        raise ConfigError(f"{name}: {hands[0]} is a hand: a prior (a grasp model) scores parallel-jaw grasps only; remove prior")
    if cfg.prior and cfg.prior_sha256 is None:
        raise ConfigError(f"{name}: prior: the model's sha256 is unset (build the config with parse_config)")
    if cfg.prior:
        _check_prior(cfg, name)
    if cfg.keep not in KEEP_CHOICES:
        raise ConfigError(f"{name}: keep must be one of {', '.join(KEEP_CHOICES)}, not {cfg.keep!r}")
    if not cfg.sources:
        raise ConfigError(f"{name}: sources is empty; give at least one source (e.g. kind = \"builtin\")")
    for i, s in enumerate(cfg.sources):
        key = ALIASES.get(s.kind.lower(), s.kind.lower())
        if key not in SOURCES:
            raise ConfigError(f"{name}: sources[{i}]: unknown kind {s.kind!r} (known: {', '.join(SOURCES)})")


def _prior(data: dict, base: Path, name: str) -> dict:
    """``prior`` (a model file, relative to the config; its sha256 read now) and ``prior_candidates``."""
    kw: dict[str, Any] = {}
    if "prior" in data:
        if not isinstance(data["prior"], str) or not data["prior"]:
            raise ConfigError(f"{name}: prior must be a model file (qdgset train), got {data['prior']!r}")
        kw["prior"] = str((base / os.path.expanduser(data["prior"])).resolve())
        if not Path(kw["prior"]).is_file():
            raise ConfigError(f"{name}: prior: {kw['prior']}: no such model file")
        kw["prior_sha256"] = _file_sha256(kw["prior"])
    if "prior_candidates" in data:
        kw["prior_candidates"] = _int(data["prior_candidates"], f"{name}: prior_candidates", lo=1)
    if "prior_filter" in data:
        kw["prior_filter"] = _int(data["prior_filter"], f"{name}: prior_filter", lo=0)
    return kw


def _file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _check_prior(cfg: GenerateConfig, name: str) -> None:
    """The prior must be a readable model of the job's gripper and protocol, for a genome-space method."""
    from qdgset.learn.model import load_model  # lazy: scikit-learn loads only for a job with a prior

    if not get_method(cfg.method).space:
        raise ConfigError(f"{name}: prior: method {cfg.method} has no genome space (a prior seeds genome-space methods)")
    try:
        model = load_model(cfg.prior)
        for g in [cfg.gripper] + [s.gripper for s in cfg.sources if s.gripper]:
            model.check(load_gripper(g), engine_protocol_id(cfg.protocol, g))
    except ConfigError as exc:
        raise ConfigError(f"{name}: prior: {exc}") from exc


def _sources(value: Any, base: Path, name: str) -> tuple[SourceSpec, ...]:
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list):
        raise ConfigError(f"{name}: sources must be a list of tables (kind, root, options), got {type(value).__name__}")
    out = []
    for i, s in enumerate(value):
        where = f"{name}: sources[{i}]"
        if not isinstance(s, dict):
            raise ConfigError(f"{where} must be a table with kind, root, options; got {s!r}")
        _unknown(s, _SOURCE_KEYS, where)
        kind = s.get("kind")
        if not isinstance(kind, str) or not kind:
            raise ConfigError(f"{where}: kind is missing (e.g. kind = \"ycb\")")
        root = s.get("root")
        if root is not None:
            if not isinstance(root, str) or not root:
                raise ConfigError(f"{where}: root must be a folder path, got {root!r}")
            rp = Path(os.path.expanduser(root))
            root = str(rp if rp.is_absolute() else (base / rp))
        elif kind.lower() != "builtin":
            raise ConfigError(f"{where}: source {kind!r} needs a root folder")
        opts = s.get("options", {}) or {}
        if not isinstance(opts, dict):
            raise ConfigError(f"{where}: options must be a table, got {opts!r}")
        limit = s.get("limit")
        if limit is not None:
            limit = _int(limit, f"{where}: limit", lo=0)
        masses = _masses(s["masses"], base, f"{where}: masses") if "masses" in s else None
        rescale = _rescale(s["rescale"], base, f"{where}: rescale", i) if s.get("rescale") is not None else None
        gripper = _gripper(s["gripper"], base, f"{where}: gripper") if s.get("gripper") is not None else None
        out.append(SourceSpec(kind=kind, root=root, options=dict(opts), masses=masses, limit=limit, rescale=rescale,
                              gripper=gripper))
    for i, spec in enumerate(out):
        ref = (spec.rescale or {}).get("reference")
        if isinstance(ref, str) and ref.startswith("source:"):
            j = int(ref.split(":", 1)[1])
            if j >= len(out) or out[j].rescale:
                raise ConfigError(f"{name}: sources[{i}]: rescale.reference {ref!r} must name another source that is "
                                  "not rescaled itself")
    return tuple(out)


def _rescale(value: Any, base: Path, where: str, index: int) -> dict:
    """``{reference, measure}``: reference a JSON file of sizes (made absolute), a list of sizes in
    metres, or ``source:N``."""

    if isinstance(value, (str, list)):
        value = {"reference": value}
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table {{reference = ..., measure = ...}}, got {value!r}")
    _unknown(value, _RESCALE_KEYS, where)
    measure = value.get("measure", "diagonal")
    if measure not in MEASURES:
        raise ConfigError(f"{where}: measure must be one of {', '.join(MEASURES)}, got {measure!r}")
    ref = value.get("reference")
    if isinstance(ref, list):
        if not ref:
            raise ConfigError(f"{where}: reference is an empty list of sizes")
        ref = [_float(v, f"{where}: reference", positive=True) for v in ref]
    elif isinstance(ref, str) and ref.startswith("source:"):
        tail = ref.split(":", 1)[1]
        if not tail.isdigit() or int(tail) == index:
            raise ConfigError(f"{where}: reference {ref!r} must be source:N with N another source's index")
    elif isinstance(ref, str) and ref:
        p = Path(os.path.expanduser(ref))
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            raise ConfigError(f"{where}: no such reference size file {p}")
        ref = str(p)
    else:
        raise ConfigError(f"{where}: reference is missing (a JSON file of sizes, a list of sizes in m, or source:N)")
    return {"reference": ref, "measure": measure}


def _masses(value: Any, base: Path, where: str) -> Any:
    if value is None:
        return None
    if isinstance(value, str):
        p = Path(os.path.expanduser(value))
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            raise ConfigError(f"{where}: no such mass table {p}")
        return str(p)
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out[str(k)] = _float(v, f"{where}: {k}", positive=True)
        return out
    raise ConfigError(f"{where} must be a JSON file or a table {{name = kg}}, got {value!r}")


def _unknown(d: dict, known: set[str], where: str) -> None:
    bad = sorted(set(map(str, d)) - known)
    if bad:
        raise ConfigError(
            f"{where}: unknown key{'s' if len(bad) > 1 else ''} {', '.join(map(repr, bad))} (known: {', '.join(sorted(known))})"
        )


def _int(v: Any, where: str, *, lo: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise ConfigError(f"{where} must be an integer, got {v!r}")
    if lo is not None and v < lo:
        raise ConfigError(f"{where} must be >= {lo}, got {v}")
    return int(v)


def _float(v: Any, where: str, *, positive: bool) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where} must be a number, got {v!r}")
    f = float(v)
    if f != f or f in (float("inf"), float("-inf")) or (positive and f <= 0) or f < 0:
        raise ConfigError(f"{where} must be a {'positive' if positive else 'non-negative'} finite number, got {v!r}")
    return f
