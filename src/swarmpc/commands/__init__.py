"""The command line's commands, one module per group; ``swarmpc.cli`` builds the parser."""
