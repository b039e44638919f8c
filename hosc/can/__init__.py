"""The CAN path to the joint drives (Sec. VIII-A): frames, transport, host interface, drive nodes."""
