"""The paper's localisation network (Table "Neural Network Description").

Input = one value per AP, dense layers 256-128-32 with ReLU, a linear 2-unit output (x, y).
`hidden` is configurable; the default is exactly the paper's.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from pipeline.options import PAPER_HIDDEN


class PaperDNN(nn.Module):
    """Multilayer perceptron: `n_inputs` → hidden ReLU layers → 2 linear outputs.

    Attributes:
        n_inputs: number of APs (input features).
        hidden: sizes of the hidden layers.
        net: the `nn.Sequential` (Linear, ReLU, …, Linear) — its state_dict keys are ``net.<i>.*``.
    """

    def __init__(self, n_inputs: int, hidden: Sequence[int] = PAPER_HIDDEN, n_outputs: int = 2) -> None:
        super().__init__()
        if n_inputs < 1 or any(h < 1 for h in hidden):
            raise ValueError(f"layer sizes must be positive: inputs {n_inputs}, hidden {tuple(hidden)}")
        self.n_inputs = n_inputs
        self.hidden = tuple(int(h) for h in hidden)
        layers: list[nn.Module] = []
        width = n_inputs
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, n_outputs))  # linear output: positions can be negative
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(batch, n_inputs) features → (batch, 2) positions (normalised units)."""
        return self.net(x)

    def architecture(self) -> dict[str, object]:
        """Description stored in model.json."""
        return {
            "type": "mlp",
            "inputs": self.n_inputs,
            "layers": [*self.hidden, 2],
            "activations": ["relu"] * len(self.hidden) + ["linear"],
        }
