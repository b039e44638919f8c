"""The controllers: the hybrid operational space controller (Secs. III, V, VII-B) and the joint PD baseline."""
