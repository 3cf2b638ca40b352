"""The authors' published networks and agents: reading them, converting the paper's public
repository into the layout the library reads, and writing our results in their layout
([the protocol: the authors' data][authors-data])."""
