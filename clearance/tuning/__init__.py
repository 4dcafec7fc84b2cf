"""Multi-objective tuning of the residual evaluation (α, β, γ) and the threshold J_th."""
