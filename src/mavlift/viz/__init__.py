"""Figures and animations of runs: ``plotdata`` and ``animdata`` say what is shown, as pure functions of a run
folder's data; ``plots`` and ``animation`` draw it (matplotlib, an optional extra, imported only by those two)."""
