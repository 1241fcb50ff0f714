"""Small helpers every layer may use: finiteness checks, seed derivation, validators, observation maps."""
