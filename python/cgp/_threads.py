"""Thread pools of cgp's own processes (the `cgp` command and the studio server).

libcgp parallelises over frames with its own OpenMP threads, and its linear algebra is small. The BLAS thread
pools in the same process (numpy's bundled OpenBLAS and the system OpenBLAS libcgp links, both pthreads, whose
threads spin after every call) then only compete with those threads for the cores: on 2 cores `cgp demo`'s
apply + mesh took 90 ms with them and 25 ms without, the studio's learn + apply 115 ms and 37 ms. A library
does not change its host process's BLAS settings, so this is for cgp's own processes only; in your own
scripts use ``threadpoolctl.threadpool_limits(1, "blas")`` or ``OPENBLAS_NUM_THREADS=1`` likewise.
"""

from __future__ import annotations


def one_blas_thread() -> bool:
    """Limits every BLAS library loaded in this process to one thread, through threadpoolctl when it is
    installed. Returns whether it could."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    threadpool_limits(limits=1, user_api="blas")
    return True
