"""The bridge's tests need the ros2 extra (cyclonedds); without it they skip, saying so."""

import pytest

pytest.importorskip("cyclonedds", reason="the bridge's tests need the ros2 extra: pip install '.[ros2]'")
