"""One BLAS thread for the controller's small matrices."""


def LimitBlasThreads() -> None:
    """Runs numpy's BLAS/LAPACK on one thread.

    The controller's matrices are at most 18 x 18; OpenBLAS's worker threads gain nothing on them and spin
    on the other core (measured: a StemShift run took 7.7 s of CPU in 4.1 s of wall time with two threads,
    3.8 s in 3.9 s with one), stealing it from the simulator and from a second process. The apps call this
    at start; a program that embeds hosc can too.
    """
    # Load every BLAS the controller uses (numpy's and scipy's bundle their own OpenBLAS) before limiting.
    import numpy.linalg  # noqa: F401
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info, threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    assert all(pool["num_threads"] == 1 for pool in threadpool_info() if pool["user_api"] == "blas")
