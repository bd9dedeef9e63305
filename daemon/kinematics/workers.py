"""Worker threads started on first use, one pool per purpose, shared by every caller in the
process (the compiled kernels release the GIL, so two cores work on one batch)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def lazy_pool(workers: int, prefix: str) -> Callable[[], ThreadPoolExecutor]:
    """A function returning one pool of ``workers`` threads named ``prefix``, made on its first
    call (thread-safe)."""
    lock = threading.Lock()
    made: list[ThreadPoolExecutor] = []

    def pool() -> ThreadPoolExecutor:
        with lock:
            if not made:
                made.append(ThreadPoolExecutor(max_workers=workers, thread_name_prefix=prefix))
            return made[0]

    return pool
