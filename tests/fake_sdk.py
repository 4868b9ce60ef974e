"""A stand-in for the lab's vendor SDK, for ``rig run --backend vendor --sdk fake_sdk:make`` in the tests.

Like the seed's ``Robot`` object: ``syncFeedback()`` returns the six joint angles in degrees, ``move(q_from,
q_to)`` takes the previous and the new setpoint, ``setSuction(on)`` switches the pump. It is ideal: the
joints are where the last move sent them, at the speed of that move over one 10 ms tick (it reports the
velocity, as an SDK whose feedback carries it does, since unpaced wall-clock differences mean nothing).
"""

TICK = 0.01

#: The SDK objects :func:`make` built, newest last (the tests read what the run did to them).
MADE = []


class FakeSDK:
    def __init__(self):
        self.q = [0.0] * 6
        self.qd = [0.0] * 6
        self.moves = 0
        self.pump_switches = []

    def syncFeedback(self):
        return {"q": list(self.q), "qd": list(self.qd)}

    def move(self, q_from, q_to):
        self.moves += 1
        self.qd = [(float(b) - float(a)) / TICK for a, b in zip(q_from, q_to)]
        self.q = [float(x) for x in q_to]

    def setSuction(self, on):
        self.pump_switches.append(bool(on))


def make():
    sdk = FakeSDK()
    MADE.append(sdk)
    return sdk


def broken():
    raise ConnectionError("no arm on /dev/ttyACM0")
