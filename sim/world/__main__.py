from sim.world.cli import main

main()
