"""LeafSystems of drake_suture, one per block of the paper's system."""
