"""The paper's published numbers and its method names, for the report."""

from __future__ import annotations

__all__ = ["PAPER_MEAN_RMS", "PAPER_TO_OURS"]


#: The paper's mean RMS on 50 dense pairs with 320 feature vertices (fig. 20), its units.
PAPER_MEAN_RMS: dict[str, float] = {"RBF": 1.6630, "Laplacian": 1.1567, "LLE patch": 1.1540, "LTS patch": 1.0783}


#: The paper's method names and the drivers here that implement them.
PAPER_TO_OURS: dict[str, str] = {"RBF": "rbf", "Laplacian": "laplacian", "LLE patch": "sslpa-lle",
                                 "LTS patch": "sslpa-ltsa"}
