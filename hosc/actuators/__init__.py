"""Series elastic actuators and their response analysis (Sec. II, Fig. 6)."""
