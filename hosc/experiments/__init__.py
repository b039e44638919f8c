"""The paper's experiments: trials, the sweep engine and the figures."""
