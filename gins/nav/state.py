"""The filter's state vectors, assembled from named blocks.

Two vectors share one list of blocks: the *nominal* state the process model
propagates (a quaternion for the attitude, geodetic position) and the *error*
state the Kalman filter estimates (phi angles, metric position errors). A block
has a dimension in each. Compiled code reaches a block through the layout's
offset arrays, indexed by the block's name (``POS``, ``VEL``, ...), never by a
number; ``-1`` marks a block that is not in this run's state.

Sign convention (docs/conventions.md#signs-of-errors-corrections-and-offsets): errors are estimated minus true, so the
correction of a nominal state by an error estimate ``dx`` is ``x (-) dx``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# block names: the index of a block in the layouts' offset arrays
POS, VEL, ATT, BA, BG, BA_RW, BG_RW, CURRENT, SPEED_SCALE, AOA, HEADING_BIAS, SURFACE_DRIFT = range(12)
N_BLOCKS = 12

#: name -> (nominal dimension, error dimension, what it is)
BLOCKS: dict[str, tuple[int, int, str]] = {
    "POS": (3, 3, "position: nominal lat, lon [rad], h [m]; error east, north, up [m]"),
    "VEL": (3, 3, "velocity over the ground, ENU [m/s]"),
    "ATT": (4, 3, "attitude: nominal quaternion q_b^n; error phi angles [rad]"),
    "BA": (3, 3, "accelerometer bias, body [m/s^2] (15 states: the whole bias; 21: its Gauss-Markov part)"),
    "BG": (3, 3, "gyro bias, body [rad/s] (15 states: the whole bias; 21: its Gauss-Markov part)"),
    "BA_RW": (3, 3, "accelerometer bias, random-walk part [m/s^2] (21 states)"),
    "BG_RW": (3, 3, "gyro bias, random-walk part [rad/s] (21 states)"),
    "CURRENT": (2, 2, "ocean current east, north [m/s]"),
    "SPEED_SCALE": (1, 1, "speed-through-water scale factor error [-] (nominal 1 + k)"),
    "AOA": (1, 1, "a glider's angle of attack at full pitch [rad] (the glide path is pitch minus it)"),
    "HEADING_BIAS": (1, 1, "heading sensor bias [rad]: measured = true + bias (dead reckoning; INS: the mag heading)"),
    "SURFACE_DRIFT": (2, 2, "drift over the ground at the surface, east, north [m/s] (dead reckoning)"),
}
NAMES = tuple(BLOCKS)
NOM_DIM = np.array([BLOCKS[n][0] for n in NAMES], dtype=np.int64)
ERR_DIM = np.array([BLOCKS[n][1] for n in NAMES], dtype=np.int64)
INS_CORE = ("ATT", "VEL", "POS", "BA", "BG")  # the nominal order of the strapdown core


@dataclass(frozen=True)
class StateLayout:
    """Which blocks a run carries, and where each sits in the nominal and error vectors.

    Parameters
    ----------
    blocks
        Block names in error-state order.
    nominal_order
        The order of the same blocks in the nominal vector (default: ``blocks``).
    """

    blocks: tuple[str, ...]
    nominal_order: tuple[str, ...] | None = None
    nom: np.ndarray = field(init=False, repr=False)
    err: np.ndarray = field(init=False, repr=False)
    n_nom: int = field(init=False)
    n_err: int = field(init=False)

    def __post_init__(self):
        unknown = [b for b in self.blocks if b not in BLOCKS]
        if unknown:
            raise ValueError(f"unknown state block(s) {unknown}")
        order = self.nominal_order or self.blocks
        if sorted(order) != sorted(self.blocks):
            raise ValueError("nominal_order must hold the same blocks")
        nom = np.full(N_BLOCKS, -1, dtype=np.int64)
        err = np.full(N_BLOCKS, -1, dtype=np.int64)
        i = 0
        for b in order:
            nom[NAMES.index(b)] = i
            i += BLOCKS[b][0]
        n_nom = i
        i = 0
        for b in self.blocks:
            err[NAMES.index(b)] = i
            i += BLOCKS[b][1]
        object.__setattr__(self, "nom", nom)
        object.__setattr__(self, "err", err)
        object.__setattr__(self, "n_nom", n_nom)
        object.__setattr__(self, "n_err", i)

    def has(self, name: str) -> bool:
        return name in self.blocks

    def e(self, name: str) -> slice:
        """The slice of block ``name`` in the error state."""
        k = NAMES.index(name)
        if self.err[k] < 0:
            raise KeyError(f"block {name} is not in this state")
        return slice(int(self.err[k]), int(self.err[k] + ERR_DIM[k]))

    def n(self, name: str) -> slice:
        """The slice of block ``name`` in the nominal state."""
        k = NAMES.index(name)
        if self.nom[k] < 0:
            raise KeyError(f"block {name} is not in this state")
        return slice(int(self.nom[k]), int(self.nom[k] + NOM_DIM[k]))


def ins_layout(states: int = 15, extra: tuple[str, ...] = ()) -> StateLayout:
    """The strapdown INS state: 15 (one bias per sensor axis) or 21 (Gauss-Markov and random walk apart),
    then the optional blocks in ``extra`` (e.g. ``CURRENT``, ``SPEED_SCALE``)."""
    core = ("POS", "VEL", "ATT", "BA", "BG") + (("BA_RW", "BG_RW") if states == 21 else ())
    nominal = INS_CORE + (("BA_RW", "BG_RW") if states == 21 else ())
    return StateLayout(core + tuple(extra), nominal + tuple(extra))


def dr_layout(extra: tuple[str, ...] = ()) -> StateLayout:
    """The dead-reckoning state: position (its vertical pinned by the depth sensor), the current,
    then the optional blocks in ``extra`` (``SPEED_SCALE``, ``HEADING_BIAS``, ``SURFACE_DRIFT``)."""
    return StateLayout(("POS", "CURRENT") + tuple(extra))
