"""Contact force allocation in the null space of the motion (Sec. VI)."""
