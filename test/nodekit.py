# SPDX-License-Identifier: Apache-2.0
"""Node objects under test without DDS publishing: a private rclpy context and recording publishers.

Shared by the node handler, hostile-input, realism, diagnosis and fuzz tests.
"""

import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message


class FakePub:
    """Stands in for a node's publisher: keeps what was published (serialized bytes, as the nodes
    publish most messages, are deserialized with the publisher's type), claims one matched reader."""

    def __init__(self, msg_type=None):
        self.msgs = []
        self.msg_type = msg_type

    def publish(self, msg):
        if isinstance(msg, bytes):
            msg = deserialize_message(msg, self.msg_type)
        elif self.msg_type is not None:
            assert isinstance(msg, self.msg_type), f"published {type(msg).__name__}, expected {self.msg_type.__name__}"
        self.msgs.append(msg)

    def get_subscription_count(self):
        return 1

    # a LatchedPublisher's interface (nodes.common): its one reader acknowledges at once, so nothing waits
    def pump(self):
        pass

    def flush(self, timeout_s, alive=None):
        return True

    def clear(self):
        self.msgs.clear()


@pytest.fixture(scope="module")
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.shutdown(context=c)


def make(cls, ctx, **params):
    """A node of ``cls`` with parameter overrides, every ``pub_*`` replaced by a FakePub."""
    node = cls(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    for name in list(vars(node)):
        if name.startswith("pub_"):
            setattr(node, name, FakePub(getattr(node, name).msg_type))
    return node


@pytest.fixture
def nodes(ctx):
    """A factory ``nodes(cls, **params)`` of nodes made with :func:`make`, all destroyed after the test."""
    made = []

    def factory(cls, **params):
        n = make(cls, ctx, **params)
        made.append(n)
        return n
    yield factory
    for n in made:
        n.destroy_node()


def stamp(t_ns):
    """A builtin_interfaces Time of ``t_ns`` nanoseconds."""
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
