"""The agent on each quadcopter: solves its own tour and flies it through MAVLink."""
