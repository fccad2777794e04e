"""Bounds that several subpackages' command-line options share.

numpy's generators take seeds in [0, 2**32) per word, and torch's manual seed must fit in
64 bits; one bound for all keeps a seed that works for one command working for the next.
A thread count far above the machine's cores only slows torch down, and very large ones
crash its thread pool, so it is capped well above any real machine. A TCP port is
1-65535; a latent size beyond a few thousand only fails to allocate.
"""

from __future__ import annotations

SEED_MAX = 2**32 - 1
THREADS_MAX = 1024
PORT_MIN, PORT_MAX = 1, 65535
LATENT_DIM_MAX = 8192
