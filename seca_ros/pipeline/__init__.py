"""The runs seca makes: a scenario simulated, a bag analysed, a pack calibrated; below the
commands and campaigns that call them, above the estimators, I/O and report they join."""
