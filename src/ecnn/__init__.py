"""ecnn: ensembles of grasp networks."""
