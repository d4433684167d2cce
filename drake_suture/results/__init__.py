"""A run's results: its summary and verdict from the logs (:mod:`.metrics`, :mod:`.verdict`), its
figures (:mod:`.plots`) and the output folder they are written to (:mod:`.files`)."""
