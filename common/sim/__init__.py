"""The offline simulator, pure: the compiled lockstep loop over runs in lanes, the channel's plan
of a whole run, the stepped reference, and the metrics."""
