"""Exceptions raised by the cpggym client."""


class CpggymError(Exception):
    """Base class of cpggym client errors."""


class ServerError(CpggymError):
    """The server answered with a typed error.

    Attributes:
        code: the protocol's error code, e.g. ``bad_action`` (docs/protocol.md).
        endpoint: the server's endpoint.
    """

    def __init__(self, code: str, message: str, endpoint: str):
        super().__init__(f"{code}: {message} (server {endpoint})")
        self.code = code
        self.message = message
        self.endpoint = endpoint


class ServerUnavailable(CpggymError):
    """The server did not answer within the timeout, or its process died.

    Attributes:
        message: what happened, without the endpoint.
        endpoint: the server's endpoint.
    """

    def __init__(self, message: str, endpoint: str):
        super().__init__(f"{message} (server {endpoint})")
        self.message = message
        self.endpoint = endpoint
