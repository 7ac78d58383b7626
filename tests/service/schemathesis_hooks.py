"""Schemathesis hooks (loaded through SCHEMATHESIS_HOOKS): how to generate the tus PATCH body."""

import schemathesis
from hypothesis import strategies as st

schemathesis.openapi.media_type("application/offset+octet-stream", st.binary(max_size=4096))
