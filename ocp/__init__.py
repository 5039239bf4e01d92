"""flexarm design and optimisation on top of ``model``: profiles, inverse dynamics, shaping, optimal slews, studies, CLI."""
