"""Robot, scene and scenario files of hosc (installed as package data)."""
