"""The HTP variants of `longhot evaluate --method htp-*` (no heavy imports: the CLI reads its choices)."""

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


HTP_METHODS: dict[str, HTPMethod] = {
    m.name: m
    for m in (
        HTPMethod("htp-nearest-frontier", oracle_closeness=False, colour_nav=False),
        HTPMethod("htp-nearest-frontier-oracle-closeness", oracle_closeness=True, colour_nav=False),
        HTPMethod("htp-nearest-frontier-colour-nav", oracle_closeness=False, colour_nav=True),
        HTPMethod("htp-nearest-frontier-oracle-closeness-colour-nav", oracle_closeness=True, colour_nav=True),
    )
}

__all__ = ["HTP_METHODS", "HTPMethod"]
