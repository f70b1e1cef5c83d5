"""The network model, pure: the packet codec, the receiver's policy, the delay laws and
a channel direction's impairment (``LinkModel``), shared by the live channel and the simulator."""
