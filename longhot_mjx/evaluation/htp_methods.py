"""The HTP variants' two pluggable parts (no heavy imports: the CLI's registry builds them).

Which variants exist, and their names, is the method registry's (`evaluation.registry`, family ``htp``);
`registry.htp_method(name)` gives the registered variant's `HTPMethod`.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class HTPMethod:
    """An HTP variant: where its closeness and its object-nav actions come from."""

    name: str
    oracle_closeness: bool
    colour_nav: bool

    @property
    def needs_checkpoint(self) -> bool:
        """The object-nav checkpoint (--checkpoint) is needed."""
        return not self.colour_nav

    @property
    def needs_closeness(self) -> bool:
        """The F_O checkpoint (--closeness) is needed."""
        return not self.oracle_closeness


__all__ = ["HTPMethod"]
