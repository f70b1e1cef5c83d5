"""The offline tools: ``teleop sim``, ``sweep`` (with its grids), ``compare``, and their figures
and recordings."""
