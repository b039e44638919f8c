"""State estimation: sensor models, contact sensing and the OC-EKF (Sec. VIII-A, ref. [3])."""
