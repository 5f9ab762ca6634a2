"""The Hierarchical Transport Policy (HTP, paper §3): its learned components and host-side modules."""
