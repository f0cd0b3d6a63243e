"""The stage-2 network layout and its weight vector (DESIGN.md §2.6).

Inputs (n_in = 2N + 13 for N wing DOFs): target (3) and velocity (3) in body
axes, gyro (3: body angular velocity, or with `stage2.gyro = "gravity"` the down
direction in body axes), the previous outputs except D (2N + 3),
bias (1). Outputs (n_out = 2N + 4): per wing DOF a scaling s and a phase p,
then tail bend, twist, spread, then the cycle duration D. One hidden layer of
H neurons, bipolar sigmoid, no output bias, so the weight count is
H·(n_in + n_out) = H·(4N + 17), the paper's chromosome length.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import read_json, write_atomic
from .genome import Genome, GenomeError

FORMAT = "patagia.brain"
VERSION = 1
# The largest |weight| a brain file may hold (docs/model.md, "Ranges of what is
# loaded"): no trained brain comes near it (the examples' largest is 41), and
# within it no weighted sum of the network comes near overflow.
MAX_WEIGHT = 1e6


class BrainError(InputError):
    """A brain file or weight vector that does not fit (one clear line)."""


@dataclass(frozen=True)
class Layout:
    """The network's layout, defined here once: sizes and where each block of
    inputs and outputs sits (`offsets`). The weight vector and brain files are
    this plain-data module's (no MuJoCo, no _core), so it owns the layout and
    the C++ loop is handed these offsets (sim.episode.core_brain); the loop
    computes none of them."""

    n_dofs: int    # N: wing joint DOFs of both wings
    n_hidden: int  # H

    @property
    def offsets(self) -> dict[str, int]:
        """Where the blocks sit (cpp/control.h NetLayout): inputs target (3),
        velocity (3), gyro (3), the previous outputs except D (2N + 3), bias (1);
        outputs s and p per DOF (2N), tail bend, twist, spread (3), D (1)."""
        n = self.n_dofs
        return {"n_wing": n, "in_target": 0, "in_velocity": 3, "in_gyro": 6,
                "in_previous": 9, "n_previous": 2 * n + 3, "in_bias": 2 * n + 12,
                "out_wing": 0, "out_tail": 2 * n, "out_cycle": 2 * n + 3}

    @property
    def n_in(self) -> int:
        return self.offsets["in_bias"] + 1  # 2N + 13

    @property
    def n_out(self) -> int:
        return self.offsets["out_cycle"] + 1  # 2N + 4

    @property
    def n_weights(self) -> int:
        return self.n_hidden * (self.n_in + self.n_out)  # H (4N + 17)

    @classmethod
    def for_genome(cls, genome: Genome, hidden_ratio: float) -> Layout:
        n_in = cls(n_dofs=genome.n_dofs, n_hidden=1).n_in
        return cls(n_dofs=genome.n_dofs, n_hidden=max(1, round(hidden_ratio * n_in)))

    def split(self, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(w1 (H, n_in), w2 (n_out, H)) views of a flat weight vector."""
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.n_weights,):
            raise BrainError(f"weight vector has {w.size} values, expected {self.n_weights} "
                             f"(H={self.n_hidden}, N={self.n_dofs})")
        k = self.n_hidden * self.n_in
        return w[:k].reshape(self.n_hidden, self.n_in), w[k:].reshape(self.n_out, self.n_hidden)


@dataclass
class Brain:
    """A trained network for one creature (the genome travels with it). A brain
    that `patagia train` wrote also carries the config it was trained with
    (`config`: plain data, every section), so that it flies as trained
    anywhere, and when it came from the structured search its parameters
    (`law`, model/structured.py), so that a search can go on from them."""

    genome: Genome
    layout: Layout
    weights: np.ndarray
    config: dict | None = None
    law: np.ndarray | None = None

    def to_dict(self) -> dict:
        out = {"format": FORMAT, "version": VERSION, "n_dofs": self.layout.n_dofs,
               "n_hidden": self.layout.n_hidden, "weights": [float(x) for x in self.weights],
               "genome": self.genome.to_dict()}
        if self.law is not None:
            out["law"] = [float(x) for x in self.law]
        if self.config is not None:
            out["config"] = self.config
        return out

    def save(self, path: str | Path) -> None:
        """Write the brain as JSON, atomically (patagia.files)."""
        write_atomic(path, json.dumps(self.to_dict()) + "\n")

    @classmethod
    def from_dict(cls, data: object, ranges=None) -> Brain:
        if not isinstance(data, dict):
            raise BrainError("brain: expected a JSON object")
        if data.get("format") != FORMAT:
            raise BrainError(f"brain: format must be {FORMAT!r}")
        if data.get("version") != VERSION:
            raise BrainError(f"brain: version must be {VERSION}")
        try:
            genome = Genome.from_dict(data.get("genome"), ranges)
        except GenomeError as e:
            raise BrainError(f"brain.genome: {e}") from None
        n_dofs, n_hidden, weights = data.get("n_dofs"), data.get("n_hidden"), data.get("weights")
        if not isinstance(n_hidden, int) or isinstance(n_hidden, bool) or n_hidden < 1:
            raise BrainError("brain.n_hidden: expected a positive integer")
        if n_dofs != genome.n_dofs:
            raise BrainError(f"brain.n_dofs = {n_dofs!r} does not match its genome "
                             f"({genome.n_dofs} wing DOFs)")
        if not isinstance(weights, list) or not all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in weights):
            raise BrainError("brain.weights: expected a list of numbers")
        w = np.array(weights, dtype=np.float64)
        if not np.all(np.isfinite(w)):
            raise BrainError("brain.weights: every weight must be finite")
        too_big = np.flatnonzero(np.abs(w) > MAX_WEIGHT)
        if too_big.size:
            i = int(too_big[0])
            raise BrainError(f"brain.weights[{i}] = {w[i]:g}: a weight must be within "
                             f"±{MAX_WEIGHT:g} (trained brains stay within tens; beyond it "
                             "the network's sums head for overflow)")
        layout = Layout(n_dofs=genome.n_dofs, n_hidden=n_hidden)
        layout.split(w)
        config, law = data.get("config"), data.get("law")
        if config is not None and not isinstance(config, dict):
            raise BrainError("brain.config: expected a table of config sections")
        if law is not None:
            if not isinstance(law, list) or not all(
                    isinstance(x, int | float) and not isinstance(x, bool) for x in law):
                raise BrainError("brain.law: expected a list of numbers")
            law = np.array(law, dtype=np.float64)
            if not np.all(np.isfinite(law)) or np.any(np.abs(law) > MAX_WEIGHT):
                raise BrainError(f"brain.law: every parameter must be finite and within "
                                 f"±{MAX_WEIGHT:g}")
        return cls(genome=genome, layout=layout, weights=w, config=config, law=law)

    @classmethod
    def load(cls, path: str | Path, ranges=None) -> Brain:
        p = Path(path)
        data = read_json(p, "brain", BrainError)
        try:
            return cls.from_dict(data, ranges)
        except BrainError as e:
            raise BrainError(f"{p}: {e}") from None
