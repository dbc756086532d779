"""Path planning: visibility graphs, the GNN and exact planners, the 3-D plane-of-motion planners."""
