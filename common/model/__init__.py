"""The plant, pure: the 2-link arm's dynamics, the water (point drag, Morison strip theory),
RK4, and the branch-free trigonometry the compiled loops vectorize."""
