"""flexarm physics: scenes, assumed modes, Lagrangian dynamics as CasADi Functions, simulation. Nothing here optimises."""
