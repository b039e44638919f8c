"""Motion planning: the static walk's footstep planner (Sec. VII-A), balance plans, reference layouts."""
