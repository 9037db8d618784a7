"""The SB3 training scripts and their helpers (installed as ``auv_marl.training``).

Run them as scripts from a checkout (``python training/train.py ...``) or as modules
(``python -m auv_marl.training.train ...``); docs/training.md has the commands.
"""

# The folder is top-level in the repository but installs as auv_marl.training; a top-level
# `training` is a name other distributions use, so the old import fails here
# with the new name rather than shadowing or being shadowed by it.
if __name__ != "auv_marl.training":
    raise ImportError(
        f"auv-marl's training package is imported as `auv_marl.training` since 0.2.0, not as "
        f"`{__name__}` (a top-level `training` is a name other distributions use; if you meant "
        f"that one, you imported this folder because the auv-marl checkout is on sys.path)"
    )
