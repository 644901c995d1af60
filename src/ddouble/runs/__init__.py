"""Single-robot runs (``ddouble walk``)."""
