"""Frozen, versioned presets of the synthetic dataset.

The numbers are fixed by :data:`SYNTH_VERSION`; they were chosen for realism (CO3D-like paths and
image sizes) and must never be tuned to favour a method. Change them only together with a new
version string.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from .procedural import HELDOUT_CAPTURES, PROCEDURAL_CATEGORIES, TRAIN_CAPTURES
from .shapes import ALL_CATEGORIES, SEEN_CATEGORIES, UNSEEN_CATEGORIES

__all__ = ["SYNTH_VERSION", "PROCEDURAL_VERSION", "PROCEDURAL_DEFORM_VERSION",
           "PROCEDURAL_ARC_VERSION", "SYNTH_KINDS",
           "SynthPreset", "PRESETS",
           "get_preset"]

SYNTH_VERSION = "1.0"
#: version of the procedural generator (:mod:`.procedural`, the ``proc`` preset)
PROCEDURAL_VERSION = "2.0"
#: version 2.1 of the procedural generator: version 2.0 plus random affine deformations
PROCEDURAL_DEFORM_VERSION = "2.1"
#: version 2.2: version 2.1 with object orbits on partial arcs and through narrower lenses
PROCEDURAL_ARC_VERSION = "2.2"
#: generator kinds: the 14 fixed categories of version 1.0, or procedural scenes (2.0)
SYNTH_KINDS = ("categories", "procedural")


@dataclass(frozen=True)
class SynthPreset:
    """All parameters of one synthetic dataset (see module docstring).

    Attributes:
        name: preset name.
        image_hw: ``(H, W)`` pixels.
        num_frames: frames per sequence.
        seen_categories, unseen_categories: category names (``synth_*``).
        sequences_per_seen, sequences_per_unseen: sequences per category.
        test_fraction: fraction of each category's sequences in the test split (the last ones).
        val_fraction: fraction in the val split (the ones just before the test sequences).
        low_quality_fraction: probability that a sequence is a poor capture (partial orbit, more
            shake) with ``viewpoint_quality_score`` in ``[0.05, 0.45]``; others score 1.0.
        jpeg_quality: JPEG quality of the images.
        fps: frame rate for ``frame_timestamp``.
        focal_ndc_range, fill_range, elevation_deg_range, sweep_turns_range: camera path
            distributions (see :func:`quacamfm.data.synthetic.trajectory.orbit_cameras`).
        low_quality_sweep_turns_range, low_quality_jitter: the same for poor captures.
        kind: ``"categories"`` (version 1.0: the fixed categories of :mod:`.shapes`) or
            ``"procedural"`` (version 2.0: the capture types of :mod:`.procedural`, a new
            object or scene per sequence; the focal range and paths are the capture's own).
        category_counts: ``((category, sequences), ...)`` overriding the per-category counts.
        image_hw_choices: ``((H, W), ...)`` drawn per sequence (empty: ``image_hw``).
        photometric: per-sequence photometric augmentation baked into the images (gamma,
            contrast, brightness, saturation, blur, noise, per-frame exposure jitter) and a JPEG
            quality drawn from ``jpeg_quality_range``.
        unseen_test_only: every sequence of an unseen category is in the test split.
        deform: strength of the random affine deformations (shear, stretch) of the training
            styles' objects, per primitive and per object (procedural version 2.1; 0: none,
            which reproduces version 2.0 draw for draw).
        object_focal_ndc_range, object_sweep_turns_range: ``(lo, hi)`` of the ``proc_object``
            orbits' focal length (NDC, shorter image side) and fraction of a turn (procedural
            version 2.2; empty: the capture's own version 2.0 ranges,
            :data:`~quacamfm.data.synthetic.procedural.OBJECT_FOCAL_NDC_RANGE` and
            :data:`~quacamfm.data.synthetic.procedural.OBJECT_SWEEP_TURNS_RANGE`). The held-out
            style keeps its version 2.0 ranges.
    """

    name: str
    image_hw: tuple[int, int]
    num_frames: int
    seen_categories: tuple[str, ...]
    unseen_categories: tuple[str, ...]
    sequences_per_seen: int
    sequences_per_unseen: int
    test_fraction: float = 0.2
    val_fraction: float = 0.1
    low_quality_fraction: float = 0.1
    jpeg_quality: int = 90
    fps: float = 30.0
    focal_ndc_range: tuple[float, float] = (1.5, 2.6)
    fill_range: tuple[float, float] = (0.75, 1.05)
    elevation_deg_range: tuple[float, float] = (5.0, 45.0)
    sweep_turns_range: tuple[float, float] = (0.7, 1.0)
    low_quality_sweep_turns_range: tuple[float, float] = (0.2, 0.45)
    low_quality_jitter: float = 3.0
    version: str = SYNTH_VERSION
    kind: str = "categories"
    category_counts: tuple = ()
    image_hw_choices: tuple = ()
    photometric: bool = False
    jpeg_quality_range: tuple[int, int] = (55, 95)
    unseen_test_only: bool = False
    deform: float = 0.0
    object_focal_ndc_range: tuple = ()
    object_sweep_turns_range: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in SYNTH_KINDS:
            raise ValueError(f"SynthPreset.kind={self.kind!r} must be one of {SYNTH_KINDS}")
        for H, W in (self.image_hw, *self.image_hw_choices):
            if H < 8 or W < 8:
                raise ValueError(f"SynthPreset image size {(H, W)} must be at least 8x8")
        if self.num_frames < 2:
            raise ValueError(f"SynthPreset.num_frames={self.num_frames} must be >= 2")
        for name in ("sequences_per_seen", "sequences_per_unseen"):
            if getattr(self, name) < 0:
                raise ValueError(f"SynthPreset.{name}={getattr(self, name)} must be >= 0")
        known = ALL_CATEGORIES if self.kind == "categories" else PROCEDURAL_CATEGORIES
        for c in (*self.seen_categories, *self.unseen_categories,
                  *(c for c, _ in self.category_counts)):
            if c not in known:
                raise ValueError(f"unknown synthetic category {c!r} for a {self.kind!r} preset; "
                                 f"known: {list(known)}")
        for c, n in self.category_counts:
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ValueError(f"SynthPreset.category_counts: {c!r} has {n!r} sequences")
        lo, hi = self.jpeg_quality_range
        if not 1 <= lo <= hi <= 100:
            raise ValueError(f"SynthPreset.jpeg_quality_range={self.jpeg_quality_range} must "
                             "satisfy 1 <= lo <= hi <= 100")
        if not (0.0 <= self.test_fraction and 0.0 <= self.val_fraction
                and self.test_fraction + self.val_fraction < 1.0):
            raise ValueError(
                f"SynthPreset.test_fraction={self.test_fraction} and val_fraction="
                f"{self.val_fraction} must be >= 0 with a sum below 1"
            )
        if not 0.0 <= self.low_quality_fraction <= 1.0:
            raise ValueError(
                f"SynthPreset.low_quality_fraction={self.low_quality_fraction} must be in [0, 1]"
            )
        if not 0.0 <= self.deform <= 1.0 or (self.deform and self.kind != "procedural"):
            raise ValueError(f"SynthPreset.deform={self.deform} must be in [0, 1] (and 0 for "
                             "a 'categories' preset)")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"SynthPreset.jpeg_quality={self.jpeg_quality} must be in [1, 100]")
        for name, top in zip(_OBJECT_CAPTURE_FIELDS, (float("inf"), 1.0)):
            r = getattr(self, name)
            if not r:
                continue
            ok = self.kind == "procedural" and len(r) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in r)
            if not (ok and 0.0 < r[0] <= r[1] <= top):
                raise ValueError(f"SynthPreset.{name}={r!r} must be empty or (lo, hi) with "
                                 f"0 < lo <= hi <= {top} (a 'procedural' preset only)")

    @property
    def categories(self) -> tuple[str, ...]:
        return self.seen_categories + self.unseen_categories

    def sequences_for(self, category: str) -> int:
        counts = dict(self.category_counts)
        if category in counts:
            return int(counts[category])
        return self.sequences_per_seen if category in self.seen_categories else (
            self.sequences_per_unseen
        )

    def object_capture(self) -> dict:
        """The ``proc_object`` range arguments of
        :func:`~quacamfm.data.synthetic.procedural.procedural_sequence` this preset sets."""
        return {k: tuple(getattr(self, k)) for k in _OBJECT_CAPTURE_FIELDS if getattr(self, k)}

    def to_dict(self) -> dict:
        """All fields; a version 1.0 (``"categories"``) preset leaves out the fields added with
        version 2.0, so its ``synth_meta.json`` stays byte-identical to earlier releases."""
        d = asdict(self)
        if self.kind == "categories":
            for k in _V2_FIELDS:
                d.pop(k)
        if self.deform == 0.0:  # version 2.0 metadata stays byte-identical
            d.pop("deform")
        for k in _OBJECT_CAPTURE_FIELDS:
            if not d[k]:  # so does version 2.1's
                d.pop(k)
        return d


#: the version 2.2 fields: ranges of the object orbits (focal length, fraction of a turn)
_OBJECT_CAPTURE_FIELDS = ("object_focal_ndc_range", "object_sweep_turns_range")
_V2_FIELDS = ("kind", "category_counts", "image_hw_choices", "photometric",
              "jpeg_quality_range", "unseen_test_only")


# version 2.0 (procedural): a new object or scene per sequence, four capture types (object
# orbits, orbits inside rooms, forward-facing, walk-throughs), random materials, natural-image
# and procedural textures, lights, focal lengths and aspect ratios, photometric augmentation;
# plus a held-out renderer style (test split only). 24 frames per sequence.
_PROC = SynthPreset(
    name="proc",
    image_hw=(144, 192),
    num_frames=24,
    seen_categories=TRAIN_CAPTURES,
    unseen_categories=HELDOUT_CAPTURES,
    sequences_per_seen=0,
    sequences_per_unseen=0,
    category_counts=(("proc_object", 800), ("proc_room", 250), ("proc_forward", 150),
                     ("proc_walk", 300), ("heldout_object", 100)),
    image_hw_choices=((144, 192), (192, 144), (160, 160), (135, 240), (150, 200)),
    photometric=True,
    low_quality_fraction=0.0,
    unseen_test_only=True,
    kind="procedural",
    version=PROCEDURAL_VERSION,
)

# version 2.1: the version 2.0 generator plus random affine deformations (shear, stretch) of
# every training object, and more, shorter sequences against memorisation (12 frames, 2,270
# training-style sequences against 1,500 of 24; same capture types and held-out style)
_PROC_DEFORM = replace(
    _PROC,
    name="proc_deform",
    num_frames=12,
    test_fraction=0.1,
    val_fraction=0.05,
    category_counts=(("proc_object", 1500), ("proc_room", 400), ("proc_forward", 120),
                     ("proc_walk", 250), ("heldout_object", 50)),
    version=PROCEDURAL_DEFORM_VERSION,
    deform=0.5,
)

# version 2.2: version 2.1 with the object orbits' capture widened towards how people photograph
# an object by hand: from a short arc in front of it (a tenth of a turn, 36 degrees) to a full
# walk-around, instead of a quarter turn at least; and lenses from wide (85 degrees across the
# shorter side) to a phone's 2x-3x zoom or a stabilised video crop (f = 5.0 NDC, 23 degrees),
# instead of 35 degrees at the narrowest. Same seeds give the same scenes, textures, sizes and
# photometry as version 2.1 (only those two drawn values move); rooms, forward-facing captures,
# walk-throughs and the held-out style are version 2.1's draw for draw.
_PROC_ARC = replace(
    _PROC_DEFORM,
    name="proc_arc",
    version=PROCEDURAL_ARC_VERSION,
    object_focal_ndc_range=(1.1, 5.0),
    object_sweep_turns_range=(0.1, 1.0),
)


PRESETS: dict[str, SynthPreset] = {
    # for tests: seconds. Fewer than 50 frames per sequence (CO3D filters drop < 50 frames).
    "tiny": SynthPreset(
        name="tiny",
        image_hw=(48, 64),
        num_frames=12,
        seen_categories=("synth_mug", "synth_chair", "synth_vase"),
        unseen_categories=("synth_ball", "synth_couch"),
        sequences_per_seen=3,
        sequences_per_unseen=3,
    ),
    # quick experiments: 360 sequences x 50 frames
    "small": SynthPreset(
        name="small",
        image_hw=(144, 192),
        num_frames=50,
        seen_categories=SEEN_CATEGORIES,
        unseen_categories=UNSEEN_CATEGORIES,
        sequences_per_seen=30,
        sequences_per_unseen=15,
    ),
    # training scale: 10 x 170 + 4 x 75 = 2000 sequences x 50 frames
    "default": SynthPreset(
        name="default",
        image_hw=(144, 192),
        num_frames=50,
        seen_categories=SEEN_CATEGORIES,
        unseen_categories=UNSEEN_CATEGORIES,
        sequences_per_seen=170,
        sequences_per_unseen=75,
    ),
    "proc": _PROC,
    "proc_deform": _PROC_DEFORM,
    "proc_arc": _PROC_ARC,
    # version 2.1 at 1.8 x the sequences (same generator, frames per sequence and splits), chosen
    # with margin for the issue-17 data budget (generation plus feature cache at most 60 min on
    # the 2-core machine; measured 45.5 min); 4,086 training-style sequences
    "proc_deform_large": replace(
        _PROC_DEFORM,
        name="proc_deform_large",
        category_counts=(("proc_object", 2700), ("proc_room", 720), ("proc_forward", 216),
                         ("proc_walk", 450), ("heldout_object", 50)),
    ),
    # the same generator at test scale (seconds)
    "proc_tiny": SynthPreset(
        name="proc_tiny",
        image_hw=(48, 64),
        num_frames=8,
        seen_categories=TRAIN_CAPTURES,
        unseen_categories=HELDOUT_CAPTURES,
        sequences_per_seen=2,
        sequences_per_unseen=2,
        image_hw_choices=((48, 64), (64, 48)),
        photometric=True,
        low_quality_fraction=0.0,
        unseen_test_only=True,
        kind="procedural",
        version=PROCEDURAL_VERSION,
    ),
}


def get_preset(preset: str | SynthPreset = "tiny", **overrides) -> SynthPreset:
    """A preset with overrides applied.

    Besides any :class:`SynthPreset` field, two shortcuts are accepted: ``categories`` (a list of
    category names; each is seen or unseen as in :data:`SEEN_CATEGORIES` /
    :data:`UNSEEN_CATEGORIES`) and ``num_sequences`` (sets both per-category counts). ``None``
    values are ignored.
    """
    if isinstance(preset, SynthPreset):
        p = preset
    elif preset in PRESETS:
        p = PRESETS[preset]
    else:
        raise ValueError(f"unknown synthetic preset {preset!r}; known: {sorted(PRESETS)}")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    cats = overrides.pop("categories", None)
    if cats is not None:
        cats = list(dict.fromkeys(cats))
        proc = p.kind == "procedural"
        known = PROCEDURAL_CATEGORIES if proc else ALL_CATEGORIES
        bad = [c for c in cats if c not in known]
        if bad or not cats:
            raise ValueError(f"unknown synthetic categories {bad or cats}; known: "
                             f"{list(known)}")
        seen, unseen = ((TRAIN_CAPTURES, HELDOUT_CAPTURES) if proc
                        else (SEEN_CATEGORIES, UNSEEN_CATEGORIES))
        overrides["seen_categories"] = tuple(c for c in cats if c in seen)
        overrides["unseen_categories"] = tuple(c for c in cats if c in unseen)
    n = overrides.pop("num_sequences", None)
    if n is not None and not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"num_sequences (--num-sequences) must be an integer >= 1 per "
                         f"category, got {n!r}")
    nf = overrides.get("num_frames")
    if nf is not None and not (isinstance(nf, int) and not isinstance(nf, bool) and nf >= 2):
        raise ValueError(f"num_frames (--num-frames) must be an integer >= 2 per sequence, "
                         f"got {nf!r}")
    if n is not None:
        overrides["sequences_per_seen"] = int(n)
        overrides["sequences_per_unseen"] = int(n)
        overrides["category_counts"] = ()
    known = {f.name for f in fields(SynthPreset)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ValueError(f"unknown synthetic preset parameters {bad}; known: {sorted(known)}")
    for k in ("image_hw", "seen_categories", "unseen_categories", *_OBJECT_CAPTURE_FIELDS):
        if k in overrides:
            overrides[k] = tuple(overrides[k])
    for k in ("category_counts", "image_hw_choices"):
        if k in overrides:
            overrides[k] = tuple(tuple(x) for x in overrides[k])
    return replace(p, **overrides)
