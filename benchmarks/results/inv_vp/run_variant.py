"""Run the CLI with inv's prior residual variant: current | plain | turn-expansion."""
import sys
import numpy as np
from swf_gtsam.window.invariant import InvariantPrior, chart_difference

variant = sys.argv.pop(1)
if variant == "plain":
    def plain(self, x):
        return chart_difference(self.columns, x, self._flat[0], np.array(self.centre))
    InvariantPrior._delta_flat = plain
elif variant == "turn-expansion":
    InvariantPrior.mean_headings = property(
        lambda self: np.zeros(len(self.columns.pose) if self.keys else 0))
else:
    assert variant == "current"
from swf_gtsam.cli import main
sys.exit(main())
