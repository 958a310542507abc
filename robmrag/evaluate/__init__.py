"""Running a method over the frozen test episodes, and the benchmark's metrics."""
