"""Pure math of the danger index and the virtual forces (eqs 1-10); imports no Drake systems."""
