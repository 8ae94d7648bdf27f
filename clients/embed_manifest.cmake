# Writes OUT: clients/data_manifest.json (IN) as a C++ string constant, the manifest `navchat data` checks.
file(READ ${IN} text)
file(WRITE ${OUT}.tmp "// Generated from clients/data_manifest.json by embed_manifest.cmake.\n"
  "namespace navchat::clients::data {\nextern const char kManifestJson[];\n"
  "const char kManifestJson[] = R\"navchat_manifest(${text})navchat_manifest\";\n}  // namespace navchat::clients::data\n")
file(RENAME ${OUT}.tmp ${OUT})
