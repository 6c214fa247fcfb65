"""Pure control laws: IBVS, gimbal, deck-velocity estimator, path tracker, command mux."""
