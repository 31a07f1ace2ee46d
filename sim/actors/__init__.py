"""The obstacles a trial scripts: people, throwers, balls, sticks and static boxes."""
