"""boomsim: a MuJoCo-backed testbed for energy-saving motion control of hydraulic arms."""

from boomsim import jit_cache as _jit_cache

_jit_cache.configure()          # before any kernel is decorated: the cache must follow every source file
