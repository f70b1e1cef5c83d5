"""The channel process (the delaying network): ``python -m channel``;
its impairment model is ``common.linkmodel.LinkModel``."""
