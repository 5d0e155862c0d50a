"""Shape families with attributes: the training data of the bundled encoder (``train_bundled.py``).

Seven families (box, sphere, cylinder, cone, torus, pyramid, capsule) with an optional size, a
deformation or surface detail, rounded edges and a random turn about y (``attributed_shape``),
and their English captions (``caption``). Genus-0 families are maps of one icosphere
(``mideform.geometry.shapes.icosphere``), so all of them share its topology (and a scene can
render any of them by updating vertex positions); the torus is a (u, v) grid.

Moved here from ``mideform.geometry.shapes``, which keeps the primitives the package itself uses;
the random streams are unchanged, so seeds give the shapes they gave there.
"""
from __future__ import annotations

import numpy as np

from mideform.geometry.shapes import icosphere

__all__ = ["FAMILIES", "SIZES", "DEFORMS", "SURFACES", "torus", "family_surface", "surface_height", "ROUNDNESS",
           "ROUNDED", "FLAT_FACED", "MILD", "MILD_SURFACE", "strength_band", "twist_about_y", "smooth_displacement",
           "WARPS", "WARP_AMOUNT", "part_warp", "turn_about_y", "attributed_shape", "CHANGE_FAMILIES", "CHANGE_MILD",
           "sphere_to", "caption"]

FAMILIES = ("box", "sphere", "cylinder", "cone", "torus", "pyramid", "capsule")
SIZES = ("tall", "wide", "flat", "long")
DEFORMS = ("tapered", "bent", "twisted")
SURFACES = ("bumpy", "spiky", "ridged")


def torus(n_major: int = 48, n_minor: int = 24, R: float = 0.7, r: float = 0.3):
    """Torus around the y axis: n_major·n_minor vertices."""
    u = np.linspace(0, 2 * np.pi, n_major, endpoint=False)
    v = np.linspace(0, 2 * np.pi, n_minor, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(R + r * np.cos(vv)) * np.cos(uu), r * np.sin(vv), (R + r * np.cos(vv)) * np.sin(uu)], -1)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    F = np.concatenate([np.stack([a, d, b], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])
    return V.reshape(-1, 3), F.astype(np.int64)


def _pnorm(A: np.ndarray, p: float) -> np.ndarray:
    """Row-wise p-norm of |A| (n,k) -> (n,1); p = inf is the max."""
    A = np.abs(A)
    if np.isinf(p):
        return A.max(axis=1, keepdims=True)
    m = A.max(axis=1, keepdims=True)  # scaled, so that large p does not overflow
    return m * ((A / np.maximum(m, 1e-12)) ** p).sum(axis=1, keepdims=True) ** (1 / p)


ROUNDNESS = (4.0, 40.0)  # range of the superellipsoid exponent of rounded edges (inf: sharp)
ROUNDED = 2 / 3  # default share of flat-faced shapes whose edges are rounded
FLAT_FACED = ("box", "cylinder", "cone", "pyramid")  # the families whose edges can be rounded


def _roundness(rng: np.random.Generator, rounded: float) -> float:
    """Edge sharpness of a flat-faced shape: with probability ``rounded`` an exponent log-uniform
    in ROUNDNESS (4: well rounded, 40: nearly sharp), else sharp (inf). rounded=0 draws nothing
    from rng, so the shapes are exactly those made before edges could be rounded."""
    if rounded <= 0 or rng.random() >= rounded:
        return np.inf
    return float(np.exp(rng.uniform(*np.log(ROUNDNESS))))


def family_surface(family: str, P: np.ndarray, p: float = np.inf) -> np.ndarray:
    """Map unit-sphere points P (n,3) to a family's surface (about [-1,1]³, y up).

    p : exponent of the superellipsoid that box, cylinder, pyramid and cone are made of; inf gives
    sharp edges, smaller values round them (2 would be the sphere). Renders of rounded boxes teach
    the bundled model that the shapes between a sphere and a cube are cube-like too, so "a cube"
    pulls a sphere towards one step by step.
    """
    x, y, z = P.T
    rxz = np.hypot(x, z)
    if family == "sphere":
        return P.copy()
    if family in ("box", "pyramid"):
        b = P / _pnorm(P, p)
        if family == "box":
            return b
        return b * np.c_[(1 - b[:, 1]) / 2, np.ones(len(P)), (1 - b[:, 1]) / 2]
    cyl = P / _pnorm(np.c_[y, rxz], p)  # radius 1, height 2, flat caps
    if family == "cylinder":
        return cyl
    if family == "cone":
        return cyl * np.c_[(1 - cyl[:, 1]) / 2, np.ones(len(P)), (1 - cyl[:, 1]) / 2]
    if family == "capsule":
        Q = P * 0.5
        Q[:, 1] += 0.5 * np.sign(y)
        return Q
    raise ValueError(f"unknown family {family!r}; choose one of: {', '.join(FAMILIES)}")


# Mild strengths (``attributed_shape(mild=…)``): the band below each attribute's usual range, so that
# a plain caption's score falls off gradually as a shape departs from the plain shape.
MILD = {"tall": (1.35, 2.0), "flat": (1.35, 2.0), "wide": (1.2, 1.5), "long": (2.0, 2.6),
        "tapered": (0.2, 0.55), "bent": (0.2, 0.5), "twisted": (0.6, 1.6)}
MILD_SURFACE = (0.35, 1.0)  # amplitude factor of mild bumps, spikes and ridges


def surface_height(kind: str, X: np.ndarray, d: np.ndarray, y: np.ndarray, rng: np.random.Generator,
                   bump_frequency=(3, 6), spike: float = 0.35) -> np.ndarray:
    """Heights (n,) of a surface attribute: bumps (a sum of random waves over the points X (n,3)),
    spikes (around random directions, against the unit directions d (n,3)) or ridges (waves along the
    heights y (n,)). Shared by the primitives (``_surface``) and the objects
    (``training.objects.object_surface``), which differ in X, the wave frequencies, the spikes'
    height and the direction they displace along; the random draws come in one order for both."""
    if kind == "bumpy":
        h = np.zeros(len(X))
        for _ in range(6):
            k = rng.normal(size=3) * rng.uniform(*bump_frequency)
            h += np.sin(X @ k + rng.uniform(0, 2 * np.pi))
        return 0.05 * h / np.sqrt(6) + 0.02
    if kind == "spiky":
        dirs = rng.normal(size=(int(rng.integers(14, 26)), 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return spike * (np.clip(d @ dirs.T, 0, 1) ** 60).max(axis=1)
    if kind == "ridged":
        return 0.06 * np.sin(rng.uniform(14, 20) * y + rng.uniform(0, 2 * np.pi))
    raise ValueError(f"unknown surface {kind!r}")


def _surface(kind: str, V: np.ndarray, P: np.ndarray, rng: np.random.Generator, weak: bool = False) -> np.ndarray:
    """Displace V (n,3) along P's radial directions for a surface attribute (``weak``: at a mild amplitude)."""
    d = P / np.linalg.norm(P, axis=1, keepdims=True)
    if weak:
        return V + rng.uniform(*MILD_SURFACE) * (_surface(kind, V, P, rng) - V)
    h = surface_height(kind, d, d, V[:, 1], rng)
    if kind == "ridged":  # ridges push sideways only
        d = np.c_[d[:, 0], np.zeros(len(d)), d[:, 2]]
    return V + h[:, None] * d


def strength_band(weak: bool) -> dict | None:
    """The strengths a size or deformation is drawn from: None (the usual ranges) unless ``weak``,
    then ``MILD``."""
    return MILD if weak else None


def _strength(usual: float, kind: str, rng: np.random.Generator, strengths: dict | None) -> float:
    """``usual`` (already drawn), or when ``strengths`` (``MILD``) is given a strength
    drawn from ``strengths[kind]`` after it, so that mild=0 leaves the random stream as it was."""
    return rng.uniform(*strengths[kind]) if strengths else usual


def _deform(kind: str, V: np.ndarray, rng: np.random.Generator, strengths: dict | None = None) -> np.ndarray:
    """Taper, bend or twist V (n,3) along y (``strengths``: ``strength_band``'s, None for the usual)."""
    x, y, z = V.T.copy()
    t = (y - y.min()) / max(np.ptp(y), 1e-9)  # 0 at the bottom, 1 at the top
    if kind == "tapered":
        s = 1 - _strength(rng.uniform(0.55, 0.8), kind, rng, strengths) * t
        return np.c_[x * s, y, z * s]
    if kind == "bent":
        f, sign = rng.uniform(0.5, 0.8), rng.choice([-1, 1])
        k = _strength(f, kind, rng, strengths) * sign
        return np.c_[x + k * (y - y.min()) ** 2 * 0.6, y, z]
    if kind == "twisted":
        return twist_about_y(V, _strength(rng.uniform(1.6, 2.6), kind, rng, strengths))
    raise ValueError(f"unknown deformation {kind!r}")


def twist_about_y(V: np.ndarray, angle: float) -> np.ndarray:
    """V (n,3) turned about y by an angle growing linearly from −angle/2 at the bottom to +angle/2
    at the top (radians; the twist of ``metrics.twist`` is ``angle``). Returns V (n,3)."""
    x, y, z = V.T
    a = angle * ((y - y.min()) / max(np.ptp(y), 1e-9) - 0.5)
    return np.c_[x * np.cos(a) - z * np.sin(a), y, x * np.sin(a) + z * np.cos(a)]


def smooth_displacement(V: np.ndarray, rng: np.random.Generator, waves: int = 6, freq: float = 2.5) -> np.ndarray:
    """A random smooth displacement of V (n,3): a sum of ``waves`` sines of the points (each with a
    random direction of ``freq`` radians per unit of V's size, a random phase and a random amplitude
    vector), scaled so that its largest component is V's size (the largest extent). Returns D (n,3):
    ``V + a * D`` moves no point by more than a of the size in any axis, in no way any caption names.

    What it is for: a text change that random changes like this satisfy (trial T's "a twisted
    chair", in the bundled model's trial notes, in the repository history before 0.2.0) lets a run score without making
    the attribute; ``benchmarks/direction_probe.py --noise`` scores them."""
    size = float(np.ptp(V, axis=0).max())
    X = (V - V.mean(axis=0)) / size
    D = np.zeros_like(V, dtype=np.float64)
    for _ in range(waves):
        D += np.sin(X @ (rng.normal(size=3) * freq) + rng.uniform(0, 2 * np.pi))[:, None] * rng.normal(size=3)
    return D * (size / np.abs(D).max())


WARPS = ("splay", "bow")  # part_warp's kinds
WARP_AMOUNT = (0.1, 0.3)  # its largest displacement, of the shape's half size


def part_warp(V: np.ndarray, rng: np.random.Generator, kind: str | None = None, amount: float | None = None,
              cut: float | None = None, top: bool | None = None, inward: bool | None = None) -> np.ndarray:
    """V (n,3), y up, about [-1,1]³, with the part below (or, with ``top``, above) the height ``cut``
    (a fraction of the height from that end) warped in a way that is no attribute: ``splay`` pushes
    it out from the y axis (``inward``: in towards it, at half the amount), most at the
    end, as a chair's legs spread; ``bow`` bends it sideways in one horizontal direction, most at
    mid-part. ``amount``: the largest push, of the half size. Neither turns anything about y
    (``metrics.twist`` of either is about 0), moves anything along y or changes the surface.
    What is not given is drawn from ``rng`` (kind from ``WARPS``, amount from ``WARP_AMOUNT``, cut
    from 0.3–0.6, top half of the time, inward a quarter of the time). Returns V (n,3).

    What it is for: runs on chair2 asked for "a twisted chair" spread its legs (stage 16 of the
    bundled model's trial notes, in the repository history before 0.2.0), and the shipped model scores chair2 with its legs
    spread at 0.28–0.37 on the twist's direction, above a 90° twist (0.29)."""
    kind = kind or WARPS[int(rng.integers(len(WARPS)))]
    if kind not in WARPS:
        raise ValueError(f"unknown warp {kind!r}; choose from {', '.join(WARPS)}")
    top = bool(rng.random() < 0.5) if top is None else top
    cut = float(rng.uniform(0.3, 0.6)) if cut is None else cut
    amount = float(rng.uniform(*WARP_AMOUNT)) if amount is None else amount
    x, y, z = V.T.copy()
    t = (y - y.min()) / max(np.ptp(y), 1e-9)
    u = np.clip((cut - (1.0 - t if top else t)) / cut, 0.0, 1.0)  # 0 past the cut, 1 at the end
    if kind == "splay":
        inward = bool(rng.random() >= 0.75) if inward is None else inward
        w = amount * u**2 * (-0.5 if inward else 1.0)
        cx, cz = x.mean(), z.mean()
        x, z = x + (x - cx) * w, z + (z - cz) * w
    else:
        a = float(rng.uniform(0, 2 * np.pi))
        w = amount * np.sin(np.pi * u)
        x, z = x + w * np.cos(a), z + w * np.sin(a)
    return np.c_[x, y, z]


def _size(kind: str, V: np.ndarray, rng: np.random.Generator, strengths: dict | None = None) -> np.ndarray:
    # After normalisation and a random turn about y, stretching x or z looks the same: "wide" and
    # "long" differ by how much one horizontal axis is stretched, not by which one.
    f = {"tall": rng.uniform(2.0, 2.8), "flat": rng.uniform(2.0, 2.8), "wide": rng.uniform(1.5, 1.9),
         "long": rng.uniform(2.6, 3.4)}[kind]
    f = _strength(f, kind, rng, strengths)
    scale = {"tall": [1, f, 1], "wide": [f, 1, 1], "flat": [1, 1 / f, 1], "long": [f, 1, 1]}[kind]
    return V * scale


def turn_about_y(V: np.ndarray, rng: np.random.Generator, turn: float | None) -> np.ndarray:
    """V (n,3) turned about y by ``turn`` radians, or by a random turn drawn from ``rng``. Returns V (n,3)."""
    a = rng.uniform(0, 2 * np.pi) if turn is None else turn
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return V @ R.T


def _turn_and_frame(V: np.ndarray, rng: np.random.Generator, turn: float | None) -> np.ndarray:
    """V (n,3) turned about y (``turn_about_y``), then centred on its bounding box with its longest
    side 2. Returns V (n,3)."""
    V = turn_about_y(V, rng, turn)
    lo, hi = V.min(0), V.max(0)
    return (V - (lo + hi) / 2) * (2 / (hi - lo).max())


def attributed_shape(family: str, size: str | None = None, modifier: str | None = None,
                     rng: np.random.Generator | None = None, subdivisions: int = 4, rounded: float = ROUNDED,
                     edges: float | None = None, mild: float = 0.0, turn: float | None = None):
    """A shape of ``family`` with an optional size (``SIZES``) and modifier (``DEFORMS`` or ``SURFACES``).

    Box, cylinder, cone and pyramid get rounded edges with probability ``rounded`` (or, when
    ``edges`` is given, that superellipsoid exponent: inf is sharp, 4 well rounded); then surface
    detail, the deformation, the size and a random rotation about y; normalised to bbox centre 0,
    longest side 2. With probability ``mild`` a shape with a size or modifier gets them at a mild
    strength (``MILD``, ``MILD_SURFACE``: the band below the usual range). ``turn``: the rotation
    about y in radians instead of a random one (``rng`` then draws nothing for it), so that a plain
    shape and its attributed twin, drawn from copies of one ``rng``, face the same way.
    Returns (V (n,3), F (m,3)).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    weak = mild > 0 and (size is not None or modifier is not None) and rng.random() < mild
    strengths = strength_band(weak)
    if family == "torus":
        V, F = torus()
        P = V - np.c_[0.7 * np.cos(np.arctan2(V[:, 2], V[:, 0])), np.zeros(len(V)), 0.7 * np.sin(np.arctan2(V[:, 2], V[:, 0]))]
    else:
        P, F = icosphere(subdivisions)
        if family not in FLAT_FACED:
            p = np.inf
        else:
            p = _roundness(rng, rounded) if edges is None else float(edges)
        V = family_surface(family, P, p)
    if modifier in SURFACES:
        V = _surface(modifier, V, P, rng, weak)
    elif modifier in DEFORMS:
        V = _deform(modifier, V, rng, strengths)
    elif modifier is not None:
        raise ValueError(f"unknown modifier {modifier!r}; choose from {', '.join(DEFORMS + SURFACES)}")
    if size is not None:
        if size not in SIZES:
            raise ValueError(f"unknown size {size!r}; choose from {', '.join(SIZES)}")
        V = _size(size, V, rng, strengths)
    return _turn_and_frame(V, rng, turn), F


CHANGE_FAMILIES = ("box", "cylinder", "cone", "pyramid", "capsule")  # what a sphere can become (same topology)
CHANGE_MILD = (0.2, 0.6)  # blend of a mild family change


def sphere_to(family: str, rng: np.random.Generator, mild: float = 0.0, turn: float | None = None,
              subdivisions: int = 4, rounded: float = ROUNDED):
    """A family change from the sphere, the demo's own edit ("a cube" from "a sphere"): the
    icosphere's points blended towards ``family``'s surface (``family_surface``, with rounded edges as
    ``attributed_shape`` draws them), fully, or with probability ``mild`` by a share from
    ``CHANGE_MILD`` (a deformation's first steps); turned about y by ``turn`` (or at random) and
    normalised as ``attributed_shape`` normalises. Returns (V (n,3), F (m,3))."""
    if family not in CHANGE_FAMILIES:
        raise ValueError(f"a sphere changes into one of {', '.join(CHANGE_FAMILIES)}, not {family!r}")
    P, F = icosphere(subdivisions)
    p = _roundness(rng, rounded) if family in FLAT_FACED else np.inf
    t = rng.uniform(*CHANGE_MILD) if rng.random() < mild else 1.0
    V = (1 - t) * P + t * family_surface(family, P, p)
    return _turn_and_frame(V, rng, turn), F


def caption(family: str, size: str | None = None, modifier: str | None = None, rounded: bool = False) -> str:
    """English caption of an attributed shape, e.g. 'a tall twisted box', 'a flat spiky disc',
    'a rounded cube' (``rounded``: a flat-faced shape with well-rounded edges)."""
    if rounded and family not in FLAT_FACED:
        raise ValueError(f"only {', '.join(FLAT_FACED)} have edges to round, not {family!r}")
    noun = family
    if family == "cylinder" and size == "flat":
        noun, size = "disc", None
    if family == "box" and size is None and modifier is None:
        noun = "cube"
    words = [w for w in (size, modifier, "rounded" if rounded else None, noun) if w]
    return ("an " if words[0][0] in "aeiou" else "a ") + " ".join(words)
