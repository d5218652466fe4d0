"""Controllers: horizontal (main + cart controller), limits, float mode."""
