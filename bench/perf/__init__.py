"""Speed: experiment-steps per second, the profile of a cell, and night-by-night regressions."""
