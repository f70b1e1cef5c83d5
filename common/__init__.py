"""What the three processes share: the pure, deterministic core (``model``, ``control``, ``coupling``,
``net``, ``side``, ``sim``, with ``config``, ``build``, ``layout``, ``checks``), compiled by ``jit``, and
the process runtime (``runtime``). ARCHITECTURE.md has the layer map."""
