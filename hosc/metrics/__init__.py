"""What a run is measured by: the run monitor, the walk's and the estimator's figures."""
