"""The channel process (delay emulator). Its real-time shell on Zenoh arrives with issue 3;
its impairment model is ``common.channel.impair``."""
