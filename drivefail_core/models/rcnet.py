"""RCNet, the paper's Recurrent Convolutional Network (Hecker, Dai, Van Gool 2018, §III-C, Fig. 1).

Inputs for the sample at time t (eq. 1): the frames V_{t-3..t} (k = 4, current frame included),
the past steering-wheel angles A_{t-4..t-1} and speeds S_{t-4..t-1} (k = 4 samples before t).

    frame ──► CNN encoder (shared, ResNet) ──► fc(1024)-ReLU-[drop]-fc(1024)-ReLU-[drop] ─┐ ×4
    LSTM(visual, 128 hidden, 4 layers) over the 4 frame features ───────── last output (128)
    LSTM(steering, 16 hidden, 2 layers) over A_{t-4..t-1} ──────────────── last output (16)
    LSTM(speed,    16 hidden, 2 layers) over S_{t-4..t-1} ──────────────── last output (16)
    concat (160) ──► task heads
      driving : fc(512)-ReLU-[drop]-fc(1) for steering and for speed (normalised targets, L2)
      failure : fc(512)-ReLU-[drop]-fc(2) per paper threshold (Safe / Hazardous, cross entropy)
                + a grid head: one logit per (T_a, T_s) on GRID_T_A × GRID_T_S (BCE), monotone
                  by construction: a looser threshold never gets a higher hazard probability;
                + with ``now_heads``, one more fc(512)-ReLU-fc(2) per paper threshold for a
                  failure at t itself (not within 2 s): what a handover of frame t removes.

Batches of overlapping windows share frames, so the model takes the *unique* frames of a batch
and an index ``frame_idx`` (B, 4) into them: every frame goes through the CNN (and the visual FC)
once per batch instead of up to four times. Dropout sits only after the CNN (the FC layers and
the heads), so MC dropout can reuse one encoder pass: see :meth:`RCNet.visual_hidden` and
:meth:`RCNet.head_pass`; a frozen encoder's features can be cached and passed instead of frames.

Two options beyond the paper (both in :class:`RCNetConfig`, so in every checkpoint):
``camera=False`` drops the CNN, the visual FC and the visual LSTM (the signals-only ablation:
the heads see the steering and speed LSTMs only), and ``signal_features="rates"`` feeds the
signal LSTMs the asinh-scaled value and step of each past sample beside it (:class:`SignalFeatures`).
A third, ``future_steps=F`` (driving task), adds a head for the human's steering and speed change
from A_{t-1}, S_{t-1} to each of t+1 … t+F: a training target only (the inputs stay the past), so
that the CNN the failure predictor inherits learns what comes before the human's manoeuvres.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

from ..constants import GRID_T_A_DEG, GRID_T_S_KMH, K, PAPER_THRESHOLDS
from .resnet import build_encoder

# the names this package has always exported: the values live in constants.py
GRID_T_A, GRID_T_S = GRID_T_A_DEG, GRID_T_S_KMH

# ImageNet statistics: the pretrained torchvision encoders expect them
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


def _mlp(d_in: int, d_hidden: int, d_out: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(inplace=True), nn.Dropout(dropout),
                         nn.Linear(d_hidden, d_out))


# the future head's targets: asinh(change / unit), the change in degrees and km/h
FUTURE_UNITS = (10.0, 2.0)


def monotone_grid(raw: torch.Tensor) -> torch.Tensor:
    """(B, n_a, n_s) unconstrained → logits non-increasing along both threshold axes.

    Row 0: L[0, j] = raw[0, 0] − Σ_{0<j'≤j} softplus(raw[0, j']). Row i: L[i] = cummin_j(L[i−1] −
    softplus(raw[i])). Any strictly decreasing grid can be written this way, so the constraint
    costs no expressiveness; it only rules out an inconsistent ordering.
    """
    inc = F.softplus(raw)
    first = raw[:, 0, :1] - torch.cat([torch.zeros_like(inc[:, 0, :1]),
                                       inc[:, 0, 1:].cumsum(-1)], dim=-1)
    rows = [first]
    for i in range(1, raw.shape[1]):
        rows.append(torch.cummin(rows[-1] - inc[:, i], dim=-1).values)
    return torch.stack(rows, dim=1)


@dataclass(frozen=True)
class RCNetConfig:
    """Everything RCNet's shape depends on; checkpoints store it (``dataclasses.asdict``) so a
    model is rebuilt exactly, whatever the defaults are by then."""
    encoder: str = "small"  # "small" | "resnet18" | "resnet34"
    task: str = "driving"  # "driving" | "failure"
    fc_dim: int = 1024
    dropout: float = 0.5
    # residual: the driving heads predict the change from the last past sample A_{t-1},
    # S_{t-1} (a skip connection, not in the paper; see docs/models.md)
    residual: bool = False
    k: int = K  # frames per window it was trained on (the LSTMs themselves take any length)
    paper_thresholds: tuple = PAPER_THRESHOLDS  # one CE head each (failure task)
    grid_t_a: tuple = GRID_T_A_DEG  # the grid head's axes (failure task)
    grid_t_s: tuple = GRID_T_S_KMH
    camera: bool = True  # False: signals only (no CNN, visual FC or visual LSTM), the ablation
    now_heads: bool = False  # failure task: also a head per paper threshold for g_t (horizon 0)
    # failure task: also a head per paper threshold for a *fresh onset* at t (g_t = 1 after 2 s
    # without failure): what the onset curve ranks by; a now head ranks failures under way first
    onset_heads: bool = False
    signal_features: str = "plain"  # "plain" (the paper) | "rates": see SignalFeatures
    # steering mean, std (deg), speed mean, std (km/h) of the normalised inputs (the training
    # data's Norm): "rates" reads the past signals in degrees and km/h
    signal_norm: tuple = (0.0, 1.0, 0.0, 1.0)
    # driving task: also a head for the human's steering and speed change from A_{t-1}, S_{t-1}
    # to each of t+1 … t+future_steps (asinh-scaled, FUTURE_UNITS): a training target only, from
    # signals a real log has, so the CNN learns what precedes what the human will do; the
    # inputs stay the past (0: none, the paper)
    future_steps: int = 0

    def __post_init__(self):
        if self.task not in ("driving", "failure"):
            raise ValueError(f"task {self.task!r}: expected 'driving' or 'failure'")
        if self.future_steps and self.task != "driving":
            raise ValueError("future_steps: a driving-model head (task='driving')")
        if self.signal_features not in SignalFeatures.KINDS:
            raise ValueError(f"signal_features {self.signal_features!r}: expected one of "
                             f"{sorted(SignalFeatures.KINDS)}")
        # plain tuples of floats: a checkpoint must hold only what torch.load(weights_only) reads
        fix = object.__setattr__
        fix(self, "paper_thresholds", tuple((float(a), float(s)) for a, s in self.paper_thresholds))
        fix(self, "grid_t_a", tuple(map(float, self.grid_t_a)))
        fix(self, "grid_t_s", tuple(map(float, self.grid_t_s)))
        fix(self, "signal_norm", tuple(map(float, self.signal_norm)))

    @classmethod
    def from_dict(cls, d: dict) -> "RCNetConfig":
        """From ``asdict(config)``; keys a later version added are left at their defaults."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


class SignalFeatures(nn.Module):
    """Past samples of one signal, normalised (B, k) → the inputs of its LSTM (B, k, F).

    ``"plain"``: the normalised sample (F = 1, the paper). ``"rates"``: also asinh(x / u) of the
    value x and of its step since the previous sample (0 at the first), in degrees or km/h
    (F = 3). A normalised steering angle is dominated by turns of hundreds of degrees, where a
    2° step is 0.01; asinh is linear below u and logarithmic above, so both stay visible.
    """
    KINDS = {"plain": 1, "rates": 3}

    def __init__(self, kind: str, mean: float, std: float, value_unit: float, step_unit: float):
        super().__init__()
        self.kind, self.dim = kind, self.KINDS[kind]
        self.mean, self.std = mean, std
        self.value_unit, self.step_unit = value_unit, step_unit

    def forward(self, past: torch.Tensor) -> torch.Tensor:
        if self.kind == "plain":
            return past.unsqueeze(-1)
        x = past * self.std + self.mean  # deg or km/h
        step = torch.diff(x, dim=1, prepend=x[:, :1])
        return torch.stack([past, torch.asinh(x / self.value_unit),
                            torch.asinh(step / self.step_unit)], dim=-1)


class RCNet(nn.Module):
    def __init__(self, config: RCNetConfig | str | None = None, task: str | None = None,
                 **options):
        """``RCNet(RCNetConfig(...))``; ``RCNet("small", "driving", dropout=0.3)`` is shorthand
        for the config with those fields."""
        super().__init__()
        if not isinstance(config, RCNetConfig):
            given = {"encoder": config, "task": task, **options}
            config = RCNetConfig(**{k: v for k, v in given.items() if v is not None})
        elif task is not None or options:
            raise TypeError("RCNet(config): pass the config alone")
        self.config = c = config
        self.task = c.task
        self.encoder_name = c.encoder
        self.residual = c.residual
        fc_dim, dropout = c.fc_dim, c.dropout
        self.drop = nn.Dropout(dropout)
        if c.camera:
            self.encoder = build_encoder(c.encoder)
            self.encoder.fc = nn.Identity()  # the ImageNet classifier is not used
            self.register_buffer("pixel_mean", torch.tensor(_MEAN).view(1, 3, 1, 1),
                                 persistent=False)
            self.register_buffer("pixel_std", torch.tensor(_STD).view(1, 3, 1, 1),
                                 persistent=False)
            self.visual_fc1 = nn.Linear(self.encoder.feature_dim, fc_dim)
            self.visual_fc2 = nn.Linear(fc_dim, fc_dim)
            self.lstm_visual = nn.LSTM(fc_dim, 128, num_layers=4, batch_first=True)
        a_mean, a_std, s_mean, s_std = c.signal_norm
        self.steer_features = SignalFeatures(c.signal_features, a_mean, a_std, 10.0, 1.0)
        self.speed_features = SignalFeatures(c.signal_features, s_mean, s_std, 10.0, 0.5)
        self.lstm_steer = nn.LSTM(self.steer_features.dim, 16, num_layers=2, batch_first=True)
        self.lstm_speed = nn.LSTM(self.speed_features.dim, 16, num_layers=2, batch_first=True)
        d = (128 if c.camera else 0) + 16 + 16
        if c.task == "driving":
            self.steer_head = _mlp(d, 512, 1, dropout)
            self.speed_head = _mlp(d, 512, 1, dropout)
            if c.future_steps:  # (steering, speed) change to t+1 … t+future_steps
                self.future_head = _mlp(d, 512, 2 * c.future_steps, dropout)
        else:
            self.paper_thresholds = c.paper_thresholds
            self.grid_t_a, self.grid_t_s = c.grid_t_a, c.grid_t_s
            self.paper_heads = nn.ModuleList(_mlp(d, 512, 2, dropout) for _ in c.paper_thresholds)
            if c.now_heads:
                self.now_heads = nn.ModuleList(_mlp(d, 512, 2, dropout)
                                               for _ in c.paper_thresholds)
            if c.onset_heads:
                self.onset_heads = nn.ModuleList(_mlp(d, 512, 2, dropout)
                                                 for _ in c.paper_thresholds)
            self.grid_head = _mlp(d, 512, len(self.grid_t_a) * len(self.grid_t_s), dropout)
            with torch.no_grad():  # start with small steps between cells: softplus(-3) ≈ 0.05
                self.grid_head[-1].bias.fill_(-3.0)
                self.grid_head[-1].bias[0] = 0.0

    # -- the three stages; forward() chains them ---------------------------------------------
    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """(U, 3, H, W) uint8 RGB → (U, D) CNN features."""
        x = (frames.float() / 255.0 - self.pixel_mean) / self.pixel_std
        return self.encoder.features(x)

    def visual_hidden(self, feats: torch.Tensor) -> torch.Tensor:
        """First visual FC + ReLU: deterministic (no dropout before it), so MC passes reuse it."""
        return F.relu(self.visual_fc1(feats))

    def head_pass(self, hidden: torch.Tensor | None, frame_idx: torch.Tensor | None,
                  steer_past: torch.Tensor, speed_past: torch.Tensor) -> dict[str, torch.Tensor]:
        """Everything after the first visual FC, for windows ``frame_idx`` (B, 4) into the U
        frames of ``hidden``; ``steer_past``/``speed_past`` (B, 4) normalised, oldest first.
        A signals-only model (``camera=False``) takes None for ``hidden`` and ``frame_idx``."""
        a, _ = self.lstm_steer(self.steer_features(steer_past))
        s, _ = self.lstm_speed(self.speed_features(speed_past))
        z = [a[:, -1], s[:, -1]]
        if self.config.camera:
            v = self.drop(F.relu(self.visual_fc2(self.drop(hidden))))  # per unique frame, once
            v, _ = self.lstm_visual(v[frame_idx])
            z.insert(0, v[:, -1])
        z = torch.cat(z, dim=-1)
        if self.task == "driving":
            steer, speed = self.steer_head(z).squeeze(-1), self.speed_head(z).squeeze(-1)
            if self.residual:
                steer, speed = steer + steer_past[:, -1], speed + speed_past[:, -1]
            out = {"steer": steer, "speed": speed}
            if self.config.future_steps:
                out["future"] = self.future_head(z).view(-1, self.config.future_steps, 2)
            return out
        raw = self.grid_head(z).view(-1, len(self.grid_t_a), len(self.grid_t_s))
        out = {"paper_logits": torch.stack([h(z) for h in self.paper_heads], dim=1),  # (B, P, 2)
               "grid_logits": monotone_grid(raw)}  # (B, n_a, n_s)
        if self.config.now_heads:
            out["now_logits"] = torch.stack([h(z) for h in self.now_heads], dim=1)  # (B, P, 2)
        if self.config.onset_heads:
            out["onset_logits"] = torch.stack([h(z) for h in self.onset_heads], dim=1)
        return out

    @classmethod
    def from_config(cls, config: RCNetConfig) -> "RCNet":
        return cls(config)

    def forward(self, frames, frame_idx, steer_past, speed_past, features=None):
        """``frames`` (U, 3, H, W) uint8, or ``features`` (U, D): their encoder outputs, cached
        for a frozen encoder; neither for a signals-only model."""
        hidden = None
        if self.config.camera:
            hidden = self.visual_hidden(self.encode(frames) if features is None else features)
        return self.head_pass(hidden, frame_idx, steer_past, speed_past)

    def dropout_modules(self):
        return [m for m in self.modules() if isinstance(m, nn.Dropout)]

    def trunk_state_dict(self) -> dict:
        """Encoder, visual FC and LSTMs: what the failure predictor inherits (paper §IV-A)."""
        return {k: v for k, v in self.state_dict().items()
                if not k.startswith(("steer_head", "speed_head", "paper_heads", "grid_head",
                                     "now_heads", "onset_heads", "future_head"))}


def hazard_probabilities(out: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Failure outputs → (paper heads P(Hazardous) (B, P), grid P(Hazardous) (B, n_a, n_s))."""
    return out["paper_logits"].softmax(-1)[..., 1], torch.sigmoid(out["grid_logits"])
