"""Connect a button's `clicked(bool)` or an action's `triggered(bool)` to a slot that takes no
argument from it. Connected directly, Qt passes the `checked` flag as the slot's first argument
whenever the slot accepts one: `import_dialog(files=())` then received `False` and failed."""
from __future__ import annotations

from collections.abc import Callable


def on_click(signal, slot: Callable[[], object]) -> None:
    """`signal` is a `clicked` or `triggered` signal; `slot` is called with no argument."""
    signal.connect(lambda *_: slot())
