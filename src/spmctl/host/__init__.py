"""Host tools: the serial link (real port, pseudo-terminal or in-process), the session streamer
with XON/XOFF flow control, the run-folder recorder and the interactive console."""
