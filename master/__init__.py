"""The master process (the operator's side): ``python -m master`` (``master.process``)."""
