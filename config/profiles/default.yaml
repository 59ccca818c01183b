# Budget for a 2-core CPU laptop: the values of config/config.yaml as they are.
{}
