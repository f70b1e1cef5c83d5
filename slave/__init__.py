"""The slave process (underwater arm). Its real-time shell on Zenoh arrives with issue 3;
its step function is ``common.side.Side(role="slave")``."""
