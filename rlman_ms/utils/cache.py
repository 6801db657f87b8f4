"""A cache of pose reads for the end of a control step.

Between the last physics substep of env.step() and its return, nothing moves, yet evaluate(),
the observation, the reward and the grasp update read the same link and actor poses many times
(each read builds a Pose from the simulator: tens of microseconds on the CPU sim). The env makes
the cache live for that stretch only; at any other time (substeps, resets, set_state, user code
between steps) every read goes to the simulator."""
from __future__ import annotations

from typing import Any, Callable


class StepCache:
    def __init__(self):
        self._values: dict[str, Any] = {}
        self.live = False

    def get(self, key: str, compute: Callable[[], Any]) -> Any:
        if not self.live:
            return compute()
        value = self._values.get(key)
        if value is None:
            value = self._values[key] = compute()
        return value

    def start(self) -> None:
        """The scene has just stopped moving: cache from here on."""
        self._values.clear()
        self.live = True

    def stop(self) -> None:
        self._values.clear()
        self.live = False
