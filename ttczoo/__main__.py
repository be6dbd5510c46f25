"""``python -m ttczoo``: see :mod:`ttczoo.cli` and :mod:`ttczoo.cli`."""

from ttczoo.cli import main

# Guarded: worker processes started with "spawn" import this module as __mp_main__.
if __name__ == "__main__":
    main()
