"""Control math, free of I/O and clocks: transforms, command filter, backstepping, PI, FOC."""
