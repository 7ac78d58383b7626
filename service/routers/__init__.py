"""The API's routers: thin, each delegating to the record and storage modules."""
