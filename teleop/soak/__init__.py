"""``teleop soak``: profiles of link phases and faults, the supervisor that plays them, hostile
packets, the per-packet ledger, and the invariants a finished soak is judged by."""
