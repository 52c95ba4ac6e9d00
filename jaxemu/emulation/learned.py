"""The learned feed-forward (docs/model.md section 15, docs/learned.md): a multilayer
perceptron on equinox that adds a correction to the reference sticks of every channel,

    ref += out_scale * mlp(features / in_scale)

after the inversion (attitude, spacecraft-state or position) and before the D/D1 terms and any
adaptation correction, so a stick law's `LawInput.ref_*` include it. Its features are signals of
the spacecraft side only (never the helicopter's state): the network is a feed-forward, and the
feedback loops and their margins stay the PID's.

`LearnedFeedforward` itself is generic: one flat feature vector in (`n_in`), one correction per
channel out (`n_out`), fixed scales. The emulation layer supplies the features: the planar layer
`planar_features` (`PLANAR_FEATURES`, scales `planar_scales`), the 3-D layer
`learned3d.spatial_features` (`SPATIAL_FEATURES`, `spatial_scales`, tag "3d"); `layer_learned`
checks a network against the layer of a dimension.

Import this module where a network is used, not at the top of a module that `import jaxemu`
loads: equinox (through jaxtyping) imports unittest and argparse, which `import jaxemu` must
not load (tests/test_package.py); `jaxemu.LearnedFeedforward` is resolved lazily.

The weights are leaves (grad reaches them; new weights never recompile); sizes, activation,
scales and the feature tag are static. The last layer starts at zero, so an untrained network
adds exactly 0; `simulate` and `monte_carlo` drop such a network before compiling
(`elide_untrained`), so its rollout equals the one without it bit for bit.
"""
from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .learned3d import SPATIAL_LEARNED, heave_scales, spatial_scales

__all__ = ["LearnedFeedforward", "Dense", "ACTIVATIONS", "PLANAR_FEATURES", "PLANAR_CHANNELS",
           "planar_scales", "planar_features", "as_learned", "check_learned",
           "describe_options", "elide_untrained", "PLANAR_LEARNED", "planar_learned",
           "LAYER_LEARNED", "layer_learned", "untrained"]

#: Hidden-layer activations by name (the JSON form records the name).
ACTIVATIONS = {"tanh": jnp.tanh, "relu": jax.nn.relu, "softplus": jax.nn.softplus,
               "silu": jax.nn.silu, "gelu": jax.nn.gelu, "elu": jax.nn.elu}

#: The planar feature vector, in order (`planar_features`, scales `planar_scales`).
PLANAR_FEATURES = ("t", "h_s", "w_s", "phi_s", "p_s", "y_s", "v_y_s", "f1", "f2",
                   "coll_ref", "roll_ref", "i1", "i2", "h_d", "dh_d", "phi_d", "dphi_d")
#: The planar correction's channels, in order.
PLANAR_CHANNELS = ("coll", "roll")
#: What the planar layer supplies a network (`LearnedFeedforward.check`).
PLANAR_LEARNED = dict(n_in=len(PLANAR_FEATURES), n_out=len(PLANAR_CHANNELS), features="planar")
#: What each dimension's layer supplies, by dims.
LAYER_LEARNED = {2: PLANAR_LEARNED, 3: SPATIAL_LEARNED}

_JSON_KEYS = ("kind", "features", "sizes", "activation", "in_scale", "out_scale", "weights",
              "biases")


def _floats(v):
    """A static tuple of Python floats (left as it is when it is not one: `check` says so)."""
    try:
        return tuple(float(x) for x in v)
    except (TypeError, ValueError):
        return v


class Dense(eqx.Module):
    """y = W x + b (W of shape (out, in)); both leaves."""
    weight: Any
    bias: Any

    def __call__(self, x):
        return jnp.matmul(x, self.weight.T, precision=jax.lax.Precision.HIGHEST) + self.bias


class LearnedFeedforward(eqx.Module):
    """out_scale * mlp(features / in_scale): `layers` (`Dense`, hidden ones followed by the
    activation, the last one linear), `in_scale` (n_in,) and `out_scale` (n_out,) fixed scales
    in the features' and the channels' units (static), `activation` (a name of `ACTIVATIONS`),
    `features` (the tag of the feature vector it was built for, e.g. "planar").

    Build it with `LearnedFeedforward.planar(model)` (the planar layer's features and scales),
    `LearnedFeedforward.spatial(model)` (the 3-D layer's, `learned3d`), `for_dims(dims,
    model)` (either), `LearnedFeedforward.create(key, in_scale, out_scale, ...)` (any feature
    vector), or
    `LearnedFeedforward.from_json(d)`; `to_json()` is the gains file's form."""
    layers: tuple
    in_scale: tuple = eqx.field(static=True, converter=_floats)
    out_scale: tuple = eqx.field(static=True, converter=_floats)
    activation: str = eqx.field(static=True, default="tanh")
    features: str = eqx.field(static=True, default="planar")

    @classmethod
    def create(cls, key, in_scale, out_scale, *, width: int = 32, depth: int = 2,
               activation: str = "tanh", features: str = "planar") -> "LearnedFeedforward":
        """`depth` hidden layers of `width` units (depth 0: one linear layer), hidden weights
        and biases uniform in +-1/sqrt(fan_in) (equinox's `nn.Linear` default), the last layer
        zero. `key`: a PRNG key or an int seed."""
        for name, v, lo in (("width", width, 1), ("depth", depth, 0)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"learned {name} must be an integer >= {lo}, got {v!r}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"learned activation must be one of {tuple(ACTIVATIONS)}, got "
                             f"{activation!r}")
        key = jax.random.PRNGKey(key) if isinstance(key, (int, np.integer)) else key
        sizes = [len(in_scale)] + [int(width)] * int(depth) + [len(out_scale)]
        dt = jnp.result_type(float)
        layers = []
        for i, k in enumerate(jax.random.split(key, len(sizes) - 1)):
            n_in, n_out = sizes[i], sizes[i + 1]
            if i == len(sizes) - 2:
                layers.append(Dense(jnp.zeros((n_out, n_in), dt), jnp.zeros((n_out,), dt)))
                continue
            kw, kb = jax.random.split(k)
            lim = 1.0 / math.sqrt(n_in)
            layers.append(Dense(jax.random.uniform(kw, (n_out, n_in), dt, -lim, lim),
                                jax.random.uniform(kb, (n_out,), dt, -lim, lim)))
        return cls(tuple(layers), in_scale, out_scale, activation, features).check()

    @classmethod
    def for_dims(cls, dims: int, model=None, *, key=0, width: int = 32, depth: int = 2,
                 activation: str = "tanh") -> "LearnedFeedforward":
        """A fresh network for the emulation layer of `dims` (2: planar, `planar_scales`; 3:
        docs/model.md section 14, `learned3d.spatial_scales`), its scales from `model` (the
        emulator's nominal `Params`; default `paper_params()`) and the layer's feature tag."""
        if dims not in LAYER_LEARNED:
            raise ValueError(f"dims must be 2 or 3, got {dims!r}")
        if model is None:
            from ..core.params import paper_params
            model = paper_params()
        i, o = (planar_scales if dims == 2 else spatial_scales)(model)
        return cls.create(key, i, o, width=width, depth=depth, activation=activation,
                          features=LAYER_LEARNED[dims]["features"])

    @classmethod
    def planar(cls, model=None, **kw) -> "LearnedFeedforward":
        """`for_dims(2, model, **kw)`: a fresh network for the planar emulation layer."""
        return cls.for_dims(2, model, **kw)

    @classmethod
    def spatial(cls, model=None, **kw) -> "LearnedFeedforward":
        """`for_dims(3, model, **kw)`: a fresh network for the 3-D emulation layer (tag "3d")."""
        return cls.for_dims(3, model, **kw)

    @property
    def sizes(self) -> tuple:
        return (len(self.in_scale),) + tuple(int(np.shape(d.bias)[-1]) for d in self.layers)

    @property
    def n_in(self) -> int:
        return len(self.in_scale)

    @property
    def n_out(self) -> int:
        return len(self.out_scale)

    def mlp(self, x):
        """The bare network on scaled features x (..., n_in) -> (..., n_out)."""
        act = ACTIVATIONS[self.activation]
        for d in self.layers[:-1]:
            x = act(d(x))
        return self.layers[-1](x)

    def __call__(self, features):
        """The correction out_scale * mlp(features / in_scale), (..., n_in) -> (..., n_out),
        in the channels' units."""
        x = jnp.asarray(features)
        x = x / jnp.asarray(self.in_scale, x.dtype)
        y = self.mlp(x)
        return y * jnp.asarray(self.out_scale, y.dtype)

    def check(self, n_in: int | None = None, n_out: int | None = None,
              features: str | None = None, name: str = "learned") -> "LearnedFeedforward":
        """Eager validation (ValueError naming the problem): known activation, finite positive
        scales, layer shapes that chain from n_in to n_out, finite concrete weights, and (when
        given) the dimensions and feature tag the caller supplies. Returns self."""
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"{name}: unknown activation {self.activation!r}; one of "
                             f"{tuple(ACTIVATIONS)}")
        for sname in ("in_scale", "out_scale"):
            s = getattr(self, sname)
            if not (isinstance(s, tuple) and len(s) >= 1
                    and all(isinstance(v, float) and math.isfinite(v) and v > 0 for v in s)):
                raise ValueError(f"{name}.{sname} must be a non-empty list of finite numbers "
                                 f"> 0, got {s!r}")
        if not (isinstance(self.layers, tuple) and self.layers
                and all(isinstance(d, Dense) for d in self.layers)):
            raise ValueError(f"{name}.layers must be a non-empty tuple of Dense layers")
        _check_shapes(self, name)
        from ..core.components import check_finite
        check_finite(self.layers, f"{name}.layers")
        for label, need, got in (("features", n_in, self.n_in), ("channels", n_out, self.n_out)):
            if need is not None and need != got:
                raise ValueError(f"{name}: a network for {got} {label} is given to a layer "
                                 f"with {need} {label} (network sizes {list(self.sizes)})")
        if features is not None and self.features != features:
            raise ValueError(f"{name}: a network for the {self.features!r} features is given "
                             f"to a layer that supplies the {features!r} ones")
        return self

    def to_json(self) -> dict:
        """{"kind": "mlp", "features", "sizes", "activation", "in_scale", "out_scale",
        "weights": [(out, in) nested lists], "biases": [(out,) lists]}; exact in float64."""
        return {"kind": "mlp", "features": self.features, "sizes": list(self.sizes),
                "activation": self.activation, "in_scale": list(self.in_scale),
                "out_scale": list(self.out_scale),
                "weights": [np.asarray(d.weight, np.float64).tolist() for d in self.layers],
                "biases": [np.asarray(d.bias, np.float64).tolist() for d in self.layers]}

    @classmethod
    def from_json(cls, d: dict, name: str = "learned") -> "LearnedFeedforward":
        """The network of `to_json`'s form, validated (ValueError naming the entry); weights
        in the run's float dtype."""
        if not isinstance(d, dict):
            raise ValueError(f"{name} must be a LearnedFeedforward or its JSON object, got "
                             f"{type(d).__name__}")
        missing = [k for k in _JSON_KEYS if k not in d]
        unknown = sorted(set(d) - set(_JSON_KEYS))
        if missing or unknown:
            raise ValueError(f"{name}: JSON form needs exactly {list(_JSON_KEYS)}; "
                             f"missing {missing}, unknown {unknown}")
        if d["kind"] != "mlp":
            raise ValueError(f"{name}.kind must be 'mlp', got {d['kind']!r}")
        if not isinstance(d["features"], str):
            raise ValueError(f"{name}.features must be a string, got {d['features']!r}")
        sizes = d["sizes"]
        if not (isinstance(sizes, list) and len(sizes) >= 2 and all(
                isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes)):
            raise ValueError(f"{name}.sizes must be a list of at least 2 positive integers, "
                             f"got {sizes!r}")
        for k in ("weights", "biases"):
            if not isinstance(d[k], list) or len(d[k]) != len(sizes) - 1:
                raise ValueError(f"{name}.{k} must hold {len(sizes) - 1} arrays (sizes "
                                 f"{sizes}), got {_count(d[k])}")
        for k, n in (("in_scale", sizes[0]), ("out_scale", sizes[-1])):
            if not isinstance(d[k], list) or len(d[k]) != n:
                raise ValueError(f"{name}.{k} must be a list of {n} numbers (sizes {sizes}), "
                                 f"got {d[k]!r}")
        layers = [Dense(_array(d["weights"][i], f"{name}.weights[{i}]", (m, n)),
                        _array(d["biases"][i], f"{name}.biases[{i}]", (m,)))
                  for i, (n, m) in enumerate(zip(sizes[:-1], sizes[1:]))]
        return cls(tuple(layers), d["in_scale"], d["out_scale"], d["activation"],
                   d["features"]).check(name=name)

    def describe(self) -> str:
        """A one-line summary: "mlp 17-32-32-2 tanh (planar features)"."""
        return (f"mlp {'-'.join(map(str, self.sizes))} {self.activation} ({self.features} "
                f"features)")


def _count(v):
    return f"{len(v)}" if isinstance(v, list) else repr(type(v).__name__)


def _array(v, label, shape):
    """v as an array of `shape` (float dtype of the run), or ValueError naming `label`."""
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a (nested) list of numbers of shape {shape}") \
            from None
    if a.shape != shape:
        raise ValueError(f"{label} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{label} must be finite (no NaN or inf)")
    return jnp.asarray(a, dtype=jnp.result_type(float))


def _check_shapes(net: LearnedFeedforward, name: str):
    n = net.n_in
    for i, d in enumerate(net.layers):
        w, b = np.shape(d.weight), np.shape(d.bias)
        if len(w) != 2 or w[1] != n or b != (w[0],):
            raise ValueError(f"{name}.layers[{i}] has weight shape {w} and bias shape {b}; "
                             f"expected (m, {n}) and (m,) after {n} inputs")
        n = w[0]
    if n != net.n_out:
        raise ValueError(f"{name}: the last layer gives {n} outputs but out_scale has "
                         f"{net.n_out} channels")


def check_learned(net, n_in=None, n_out=None, features=None, name="learned"):
    """`net.check(...)` for a `LearnedFeedforward`, TypeError for anything else."""
    if not isinstance(net, LearnedFeedforward):
        raise TypeError(f"{name} must be a jaxemu.LearnedFeedforward or its JSON object, got "
                        f"{type(net).__name__}")
    return net.check(n_in, n_out, features, name)


def as_learned(learned, *, n_in=None, n_out=None, features=None, name="learned"):
    """None, a `LearnedFeedforward` or its JSON dict -> None or the checked network."""
    if learned is None:
        return None
    if isinstance(learned, dict):
        learned = LearnedFeedforward.from_json(learned, name)
    return check_learned(learned, n_in, n_out, features, name)


def planar_learned(learned, elide: bool = False):
    """`layer_learned(learned, 2, elide)`: the planar layer's network."""
    return layer_learned(learned, 2, elide)


def layer_learned(learned, dims: int, elide: bool = False):
    """`as_learned` for the emulation layer of `dims` (2: planar, 3: section 14): a network
    built for the other layer is refused, naming both (ValueError); with `elide`, an
    untrained one is dropped (`elide_untrained`)."""
    if dims not in LAYER_LEARNED:
        raise ValueError(f"dims must be 2 or 3, got {dims!r}")
    if learned is None:
        return None
    net = as_learned(learned)
    need = LAYER_LEARNED[dims]
    if net.features != need["features"]:
        word = {2: "planar", 3: "3-D"}
        other = {v["features"]: k for k, v in LAYER_LEARNED.items()}.get(net.features)
        made = f"the {word[other]} layer" if other else "an unknown layer"
        raise ValueError(f"learned: a network for {made} ({net.features!r} features, sizes "
                         f"{list(net.sizes)}) is given to a {word[dims]} scenario, whose layer "
                         f"supplies the {need['features']!r} features "
                         f"({need['n_in']} in, {need['n_out']} channels)")
    net = net.check(**need)
    return elide_untrained(net) if elide else net


def elide_untrained(net):
    """None for a concrete network whose last layer is exactly zero (its correction is exactly
    0.0 for finite features: an untrained one), else `net`. `simulate` and `monte_carlo` drop
    such a network before compiling, so that its rollout is the program without it, bit for
    bit: XLA's CPU backend contracts a*b + c into FMAs inside its fusions, and any term added
    to the step can move fusion boundaries elsewhere in it (measured: float32, the feedback
    law's stick 1 ulp apart with adapt="disturbance", although the correction is 0.0)."""
    if net is None:
        return None
    last = net.layers[-1]
    leaves = (last.weight, last.bias)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return net
    return None if all(not np.any(np.asarray(x)) for x in leaves) else net


def untrained(net):
    """`net` with its last layer zero (weights and bias): its correction is exactly 0.0, its
    structure `net`'s (so a program compiled for it also flies `net`; `elide_untrained`
    drops it where the program without a network is wanted)."""
    last = net.layers[-1]
    zero = Dense(jnp.zeros_like(last.weight), jnp.zeros_like(last.bias))
    return eqx.tree_at(lambda n: n.layers[-1], net, zero)


def planar_scales(model) -> tuple:
    """(in_scale, out_scale) of the planar features and channels from the emulator's model
    (concrete `Params`), with T = 1/|z_w| [s] (the helicopter's heave time constant; 1.47 s
    in the paper preset), V = g_h/|z_w| [m/s] (its terminal descent speed, 14.4 m/s) and
    L = V T [m] (21.2 m):

      t: T [s]; h_s, y_s, h_d: L [m]; w_s, v_y_s, dh_d: V [m/s]; phi_s, phi_d: 1 rad;
      p_s, dphi_d: 1/T [rad/s]; f1, f2: m_s g_s / 2 [N] (hover thrust per thruster);
      coll_ref: theta_hover [rad]; roll_ref: roll_max [rad];
      i1: ixx_s / (arm T) [N s] and i2: ixx_s / arm [N s^2] (sigma_roll i1 T and sigma_roll i2:
      the roll rate change times T and the roll change, in rad);
      out: coll (coll_max - coll_min) / 2 [rad], roll (roll_max - roll_min) / 2 [rad] (half
      the stick ranges: a network output of 1 moves a stick by half its range)."""
    T, V, L = heave_scales(model)
    F = float(model.m_s) * float(model.g_s) / 2.0
    inertia = float(model.ixx_s) / float(model.arm)
    ins = (T, L, V, 1.0, 1.0 / T, L, V, F, F, float(model.theta_hover), float(model.roll_max),
           inertia / T, inertia, L, V, 1.0, 1.0 / T)
    outs = ((float(model.coll_max) - float(model.coll_min)) / 2.0,
            (float(model.roll_max) - float(model.roll_min)) / 2.0)
    return ins, outs


def planar_features(t, x_s, f1, f2, coll_ref, roll_ref, emulator, desired=None):
    """The planar feature vector `PLANAR_FEATURES` (..., 17), unscaled: t [s], the spacecraft's
    state (h, w, phi, p, y, v_y), its clipped thrusts, the nominal model's reference sticks,
    Eq. 10's integrals (i1, i2 of `EmulatorState`), and the desired trajectory's h_d, dh_d,
    phi_d, dphi_d (zeros without one: a divert). Nothing of the helicopter."""
    zero = 0.0 * x_s.h
    if desired is None:
        des = (zero, zero, zero, zero)
    else:
        hs, rs = desired.height(t), desired.roll(t)
        des = (hs.h + zero, hs.dh + zero, rs.phi + zero, rs.dphi + zero)
    cols = (t + zero, x_s.h, x_s.w, x_s.phi, x_s.p, x_s.y, x_s.v_y, f1 + zero, f2 + zero,
            coll_ref + zero, roll_ref + zero, emulator.i1 + zero, emulator.i2 + zero) + des
    return jnp.stack(jnp.broadcast_arrays(*cols), axis=-1)


def describe_options(options: dict) -> dict:
    """The options with a learned network replaced by its one-line `describe()` (for
    printing: the weights are not shown)."""
    if options.get("learned") is None:
        return options
    return {**options, "learned": as_learned(options["learned"]).describe()}
