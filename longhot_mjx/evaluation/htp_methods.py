"""The HTP variants' two pluggable parts (no heavy imports: the CLI's registry builds them).

Which variants exist, and their names, is the method registry's (`evaluation.registry`, family ``htp``);
`registry.htp_method(name)` gives the registered variant's `HTPMethod`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal


@dataclasses.dataclass(frozen=True)
class HTPMethod:
    """An HTP variant: where its closeness, its object-nav actions and its exploration come from.

    ``exploration``: ``nearest_frontier`` (the shortest path), ``cnn`` (weighted frontier exploration by
    the F_E CNN's scores, an F_E checkpoint given by --exploration) or ``gcn`` (by the Q-values of the
    F_E GCN over the graph, with F_A's latents at the node-directions: an HTP-GCN checkpoint, which
    carries its F_A, given by --exploration).
    """

    name: str
    oracle_closeness: bool
    colour_nav: bool
    exploration: Literal["nearest_frontier", "cnn", "gcn"] = "nearest_frontier"

    @property
    def needs_checkpoint(self) -> bool:
        """The object-nav checkpoint (--checkpoint) is needed."""
        return not self.colour_nav

    @property
    def needs_closeness(self) -> bool:
        """The F_O checkpoint (--closeness) is needed."""
        return not self.oracle_closeness

    @property
    def needs_exploration(self) -> bool:
        """The F_E checkpoint (--exploration) is needed."""
        return self.exploration in ("cnn", "gcn")


__all__ = ["HTPMethod"]
