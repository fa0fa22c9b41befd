"""INS/DR integrated navigation: mechanization, error model, measurements, the three filters."""
