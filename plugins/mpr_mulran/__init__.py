"""mpr plugin: the MulRan dataset (Ouster OS1-64 + Navtech scanning radar)."""
