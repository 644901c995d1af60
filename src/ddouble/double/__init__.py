"""Running a real side and a digital double together (networked or in-process lockstep)."""
