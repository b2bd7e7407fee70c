<?xml version="1.0"?>
<!-- Test input: not well-formed XML (unclosed link). -->
<robot name="broken">
  <link name="base">
</robot>
