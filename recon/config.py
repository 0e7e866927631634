"""Typed configs of the reconstruction models, their data and their training; presets.

The base config holds the paper's hyper-parameters (224², U-Net/ResNet-50, C = 256, batch 128,
2000 epochs, Adam 1e-4, 2048 points, 4 views). A preset is a dict of dotted overrides on it
(:data:`PRESETS`); a model choice adds its own overrides (:data:`MODEL_OVERRIDES`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from core.configs import apply_overrides, from_dict, load_toml, merge_overrides, require, to_dict
from core.errors import InputError

ModelName = Literal["3d43d", "3d43d-sv", "p", "p+c", "occnet", "occnet-v"]
"""The model ids (the names of :data:`MODELS`, checked equal by the tests)."""


ModelFamily = Literal["pixel-aligned", "global-feature"]
"""Pixel-aligned (U-Net features sampled at projected points) or one global image feature; each
family is one network class (:data:`recon.models.ARCHITECTURES`)."""


@dataclass(frozen=True)
class ModelOptions:
    """The switches of a model row that its network reads when it is built."""

    camera_centre: bool = False
    """The camera centre t is an input of g: g([c, p', t]) (P+C, 3D43D; pixel-aligned only)."""
    variance: bool = False
    """ĝ, the variance of g over the views, conditions the decoder f (3D43D; pixel-aligned only)."""
    view_centric: bool = False
    """Points in view 0's camera frame instead of the object's (OccNet-v; global-feature only)."""


@dataclass(frozen=True)
class ModelSpec:
    """One row of the model table: everything the code needs to know about a model besides its network."""

    name: str
    """Id used in configs, studies and run folders."""
    display: str
    """Name in tables, plots and evaluation columns."""
    family: ModelFamily
    """Which network: pixel-aligned (U-Net features sampled at projected points) or one global
    image feature (:data:`recon.models.ARCHITECTURES` holds the class of each)."""
    options: ModelOptions = ModelOptions()
    """Switches the network reads."""
    overrides: tuple[tuple[str, Any], ...] = ()
    """What choosing the model changes besides ``model.name`` (dotted keys)."""
    protocol_of: str = ""
    """The row this one retrains under another protocol (its ``overrides``), the same network:
    the paper's model it stands for in the paper's cells with as many input views as it trains on."""

    def __post_init__(self) -> None:
        pixel_only = self.options.camera_centre or self.options.variance
        if (self.family == "pixel-aligned" and self.options.view_centric) or (self.family == "global-feature" and pixel_only):
            raise ValueError(f"model {self.name!r}: options {self.options} do not apply to a {self.family} network")


#: The model table, in the paper's column order. OccNet is a single-view model in training
#: (multi-view at inference by averaging its global features, as the paper did). 3D43D-sv is 3D43D
#: trained on one view per step: the paper's Table 2 protocol ("trained with single views"), where
#: the 4-view-trained 3D43D would meet a variance feature of 0 that it never saw in training.
#: Adding a model: a row here (and, for a new family, its network in recon/models.py).
MODELS: tuple[ModelSpec, ...] = (
    ModelSpec("occnet", "OccNet", "global-feature", overrides=(("data.num_views", 1),)),
    ModelSpec("occnet-v", "OccNet-v", "global-feature", ModelOptions(view_centric=True), (("data.num_views", 1),)),
    ModelSpec("p", "P", "pixel-aligned"),
    ModelSpec("p+c", "P+C", "pixel-aligned", ModelOptions(camera_centre=True)),
    ModelSpec("3d43d", "3D43D", "pixel-aligned", ModelOptions(camera_centre=True, variance=True)),
    ModelSpec("3d43d-sv", "3D43D-sv", "pixel-aligned", ModelOptions(camera_centre=True, variance=True),
              (("data.num_views", 1),), protocol_of="3d43d"),
)
MODEL_SPECS: dict[str, ModelSpec] = {m.name: m for m in MODELS}
MODEL_NAMES: tuple[str, ...] = tuple(m.name for m in MODELS)
#: display names (tables, plots, evaluation columns), in the paper's column order
MODEL_DISPLAY_NAMES: dict[str, str] = {m.name: m.display for m in MODELS}
PIXEL_ALIGNED: tuple[str, ...] = tuple(m.name for m in MODELS if m.family == "pixel-aligned")
GLOBAL_FEATURE: tuple[str, ...] = tuple(m.name for m in MODELS if m.family == "global-feature")


@dataclass(frozen=True)
class ModelConfig:
    name: ModelName = "3d43d"
    """Which model: 3d43d (P+C+V, the full model), p, p+c (the paper's ablations), occnet, occnet-v."""
    backbone: str = "resnet50"
    """Encoder of the pixel-aligned models' U-Net: a segmentation_models_pytorch encoder name
    (resnet18/34/50 as the paper; mobilenet_v2 for small smoke runs)."""
    unet_decoder_channels: tuple[int, ...] = (256, 128, 64, 32, 16)
    """Widths of the U-Net decoder stages (one per encoder stage, 5 for a ResNet)."""
    feature_channels: int = 256
    """C: channels of the per-view feature maps (pixel-aligned models)."""
    hidden_dim: int = 256
    """Width of g and f (the paper: 256)."""
    point_blocks: int = 3
    """ResNet blocks of g, the per-view point-feature MLP."""
    decoder_blocks: int = 5
    """ResNet blocks of f, the occupancy decoder."""
    variance: Literal["elementwise", "norm"] = "elementwise"
    """3D43D's ĝ: element-wise variance over views (default), or the paper's Eq. 2, the mean over
    views of ||ḡ - g_i||₂ (one number per point)."""
    global_backbone: Literal["resnet18", "resnet34", "resnet50", "mobilenet_v3_small"] = "resnet18"
    """OccNet's global image encoder: a torchvision ResNet (OccNet: resnet18), or
    mobilenet_v3_small for small smoke runs."""
    global_dim: int = 256
    """Size of OccNet's global image feature."""
    global_norm: Literal["batch", "group"] = "batch"
    """Normalization layers of OccNet's ResNet: 'batch' (torchvision's batch norm, as OccNet) or
    'group' (GroupNorm, 32 groups): independent of the batch, so one image per step trains the same
    network that is evaluated (tiny batches, overfitting one object)."""
    encoder_weights: str = ""
    """Local file (.safetensors or a torch state dict) with ResNet weights for the image encoder;
    empty: random initialization."""

    def __post_init__(self) -> None:
        require(self.feature_channels >= 1 and self.hidden_dim >= 1, "model widths must be >= 1")
        require(self.point_blocks >= 0 and self.decoder_blocks >= 0, "model block counts must be >= 0")
        require(not (self.encoder_weights and uses_only_group_norm(self)),
                "model.encoder_weights cannot initialize a group-norm ResNet (model.global_norm = 'group'): "
                "the weights are for batch norm")

    @property
    def stride(self) -> int:
        """Input sizes of the pixel-aligned models' U-Net are multiples of this (2 ** stages)."""
        return 2 ** len(self.unet_decoder_channels)


@dataclass(frozen=True)
class DataConfig:
    root: str = ""
    """Data-set folder (our layout, or OccNet's preprocessed ShapeNet)."""
    categories: tuple[str, ...] = ()
    """Category folders or names to use (metadata.yaml names work); empty: all."""
    image_folder: str = "auto"
    """Images per object: 'img' (ours), 'img_choy2016' (OccNet's), or 'auto' (whichever exists)."""
    image_size: int = 224
    """Images are resized to this width and height (K follows)."""
    num_views: int = 4
    """Input views per object and training step, drawn at random without repetition from the
    views the data set rendered (its ``render.views.count``)."""
    num_points: int = 2048
    """Query points per object and training step, drawn at random from the point files."""
    surface_fraction: float = 0.0
    """Share of the training points drawn from points_surface.npz instead of points.npz (0: OccNet's
    uniform points only)."""
    color_jitter: tuple[float, ...] = (0.2, 0.2, 0.2, 0.02)
    """kornia ColorJiggle brightness, contrast, saturation, hue, drawn per view; all 0: off."""
    train_split: str = "train"
    """Split file (<split>.lst) used for training."""
    val_split: str = "val"
    """Split file used for validation."""
    val_objects: int = 64
    """Validation objects (the first ones of the split, in a fixed order)."""
    val_points: int = 10000
    """Fixed points per validation object (a fixed subset of points.npz)."""

    def __post_init__(self) -> None:
        require(self.image_size > 0, f"data.image_size must be > 0, got {self.image_size}")
        require(self.num_views >= 1, f"data.num_views must be >= 1, got {self.num_views}")
        require(self.num_points >= 1, f"data.num_points must be >= 1, got {self.num_points}")
        require(0.0 <= self.surface_fraction <= 1.0, f"data.surface_fraction must be in [0, 1], got {self.surface_fraction}")
        require(len(self.color_jitter) == 4 and all(v >= 0 for v in self.color_jitter),
                "data.color_jitter must be 4 numbers >= 0 (brightness, contrast, saturation, hue), "
                f"got {self.color_jitter}")


@dataclass(frozen=True)
class TrainConfig:
    lr: float = 1e-4
    """Adam learning rate (other Adam settings: PyTorch's defaults)."""
    lr_schedule: Literal["constant", "cosine"] = "constant"
    """constant: ``lr`` throughout (the paper, OccNet); cosine: ``lr · ½(1 + cos(π s / S))`` at step s
    (0-based) of S, falling towards 0 by the last step, so the last weights settle instead of being
    one sample of the constant rate's noise. With cosine, max_steps and epochs are part of every
    step's rate, so a resumed run cannot change them."""
    batch_size: int = 128
    """Objects per step."""
    epochs: int = 2000
    """Passes over the training objects (training stops at epochs or max_steps, what comes first)."""
    max_steps: int = 0
    """Stop after this many steps; 0: no limit besides epochs."""
    val_every: int = 2000
    """Validate (IoU) every this many steps, and at the end."""
    checkpoint_every: int = 500
    """Write the 'last' checkpoint every this many steps, and at the end."""
    log_every: int = 50
    """Append a training line to metrics.jsonl every this many steps."""
    iou_threshold: float = 0.2
    """Occupancy probability threshold for validation IoU (OccNet's image setting)."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where to train: auto = CUDA when available, else CPU."""
    mixed_precision: bool = True
    """bfloat16 autocast on CUDA (ignored on CPU)."""
    seed: int = 0
    """Seed of every random choice; a CPU run with the same seed is reproducible."""
    tensorboard: bool = True
    """Also write TensorBoard logs when the tensorboard package is installed."""
    sync_batch_norm: bool = False
    """Under torchrun, batch norms with statistics over the global batch (PyTorch's SyncBatchNorm
    on CUDA, an all-reduce of sums on CPU), so N processes train what one does; default: per
    process, as DDP does."""

    def __post_init__(self) -> None:
        require(self.batch_size >= 1, f"train.batch_size must be >= 1, got {self.batch_size}")
        require(self.epochs >= 1, f"train.epochs must be >= 1, got {self.epochs}")
        require(self.max_steps >= 0, f"train.max_steps must be >= 1 (or 0: no limit besides epochs), got {self.max_steps}")
        require(self.lr > 0, f"train.lr must be > 0, got {self.lr}")
        require(min(self.val_every, self.checkpoint_every, self.log_every) >= 1, "train.*_every must be >= 1")
        require(0.0 < self.iou_threshold < 1.0, f"train.iou_threshold must be in (0, 1), got {self.iou_threshold}")


#: settings added after trained runs were cached: left out of a run's content id while at these
#: defaults, so the ids (and the cached runs) of earlier configs stay valid.
ADDED_DEFAULTS: dict[str, Any] = {"train.sync_batch_norm": False, "train.lr_schedule": "constant"}


def config_for_id(cfg: "ExperimentConfig") -> dict[str, Any]:
    """``cfg`` as a dict for content ids: fields of :data:`ADDED_DEFAULTS` at their default omitted."""
    out = to_dict(cfg)
    for dotted, default in ADDED_DEFAULTS.items():
        section, key = dotted.split(".")
        if out.get(section, {}).get(key) == default:
            out[section] = {k: v for k, v in out[section].items() if k != key}
    return out


@dataclass(frozen=True)
class ExperimentConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    """The network."""
    data: DataConfig = field(default_factory=DataConfig)
    """What it is trained on."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """How it is trained."""

    def __post_init__(self) -> None:
        """The checks between sections (each section checks its own fields)."""
        m, d, t = self.model, self.data, self.train
        require(m.name not in PIXEL_ALIGNED or d.image_size % m.stride == 0,
                f"data.image_size must be a positive multiple of {m.stride} for the U-Net, got {d.image_size}")
        require(m.name != "occnet-v" or d.num_views == 1,
                f"data.num_views must be 1 for occnet-v, got {d.num_views}: its frame is view 0's, and the "
                "feature averaged over views cannot tell which view that is (more views work at inference)")
        require(t.batch_size * d.num_views >= 2 or d.image_size >= 64 or uses_only_group_norm(m),
                "train.batch_size x data.num_views must be >= 2 below 64² images (the ResNet's batch norms "
                "see a 1x1 map)")


#: presets: dotted overrides of the base (= the paper's settings).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "cpu": {
        "model.backbone": "resnet18",
        "model.unet_decoder_channels": (64, 64, 32, 32, 32),
        "model.feature_channels": 64,
        "model.hidden_dim": 64,
        "data.image_size": 64,
        "data.num_points": 1024,
        "data.surface_fraction": 0.5,
        "data.val_objects": 32,
        "data.val_points": 4096,
        # measured in studies/gap.toml (jitter-off and its seed repeat): without jitter 3D43D's
        # five-view unseen IoU is 0.460 and 0.460 against 0.408 and 0.428 with it
        "data.color_jitter": (0.0, 0.0, 0.0, 0.0),
        "train.batch_size": 8,
        "train.lr": 3e-4,
        "train.max_steps": 1500,
        "train.val_every": 250,
        "train.checkpoint_every": 250,
        "train.log_every": 10,
    },
    "smoke": {  # small enough to run anywhere: about 10 MB of weights per run
        "model.backbone": "mobilenet_v2",
        "model.global_backbone": "mobilenet_v3_small",
        "model.unet_decoder_channels": (16, 16, 16, 16, 16),
        "model.feature_channels": 16,
        "model.hidden_dim": 32,
        "model.point_blocks": 1,
        "model.decoder_blocks": 2,
        "model.global_dim": 32,
        "data.image_size": 32,
        "data.num_views": 2,
        "data.num_points": 256,
        "data.val_objects": 4,
        "data.val_points": 512,
        "train.batch_size": 2,
        "train.max_steps": 4,
        "train.val_every": 2,
        "train.checkpoint_every": 2,
        "train.log_every": 1,
    },
}

def resolve_config(
    preset: str = "paper",
    model: str | None = None,
    config_file: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> ExperimentConfig:
    """Base → preset → model choice → TOML file → explicit overrides, each a layer of overrides,
    applied together: the config is checked (its ``__post_init__``) once, as the layers leave it."""
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r} (choose from {', '.join(PRESETS)})")
    layers: list[dict[str, Any]] = [PRESETS[preset]]
    if model is not None:
        if model not in MODEL_SPECS:
            raise InputError(f"unknown model {model!r} (choose from {', '.join(MODEL_NAMES)})")
        layers.append({"model.name": model, **dict(MODEL_SPECS[model].overrides)})
    if config_file is not None:
        layers.append(load_toml(config_file))
    layers.append(overrides or {})
    return apply_overrides(ExperimentConfig(), merge_overrides(ExperimentConfig, *layers))


def config_from_dict(data: dict[str, Any]) -> ExperimentConfig:
    """Strict loader of a saved (resolved) config."""
    return from_dict(ExperimentConfig, data)


def uses_only_group_norm(m: ModelConfig) -> bool:
    """True when no image-encoder layer of the model depends on the batch (OccNet with group norm)."""
    return m.name in GLOBAL_FEATURE and m.global_norm == "group"
