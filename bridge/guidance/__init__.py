"""Pure reinsertion guidance: the paper's Algorithms 1 and 2, speed profiles, prediction."""
