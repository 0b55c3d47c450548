"""A C compiler command with a cache of its object files, for CasADi's JIT
(``kdqn_sumo.safety.mpc``).

``python jit_cc.py CC ARGS...`` runs ``CC ARGS...``; a compile (``-c SRC -o OBJ``) whose source,
arguments and compiler are the same as an earlier one copies that one's object file from the
cache instead (``$KDQN_SUMO_CACHE``, default ``~/.cache/kdqn_sumo``, subfolder ``jit``). Run as a
script, not as a module: it imports nothing of the package.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile


def cache_dir() -> str:
    root = os.environ.get("KDQN_SUMO_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "kdqn_sumo"
    )
    return os.path.join(root, "jit")


def main(argv: list[str]) -> int:
    cc, args = argv[0], argv[1:]
    if "-c" not in args or "-o" not in args:
        return subprocess.call([cc, *args])  # linking: as it is
    src, obj = args[args.index("-c") + 1], args[args.index("-o") + 1]
    key = hashlib.sha256()
    with open(src, "rb") as f:
        key.update(f.read())
    real = shutil.which(cc) or cc
    st = os.stat(real)
    key.update(
        repr((real, st.st_size, st.st_mtime_ns, [a for a in args if a not in (src, obj)])).encode()
    )
    cached = os.path.join(cache_dir(), key.hexdigest() + ".o")
    if os.path.isfile(cached):
        shutil.copyfile(cached, obj)
        return 0
    rc = subprocess.call([cc, *args])
    if rc == 0:
        try:  # store it atomically (parallel runs may compile the same source)
            os.makedirs(cache_dir(), exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=cache_dir(), suffix=".tmp")
            os.close(fd)
            shutil.copyfile(obj, tmp)
            os.replace(tmp, cached)
        except OSError:
            pass  # no cache (read-only home): compiled every time
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
